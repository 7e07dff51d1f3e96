"""The scan: move the wrist camera over the pack, detect, lift, merge into the object memory.

    poses = scan_camera_poses(spec)                       # T_world_camera grid over the pack top
    path = plan_scan_path(spec, poses, q_start)           # reachable joint configurations (GantryIK)
    result = run_scan(camera, move_to, path, detector)    # memory of fused 3D detections

`move_to(q)` drives the arm (and gantry) to `q` (the twin sets its world's joints; a real cell runs
a planned motion). The camera reports `T_world_camera` at capture time from the arm's FK, which is
what lifting uses. Registration against the plan and the store write are in `rapid.perception.pipeline`.
Frames: `world`; units: m, s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import UnreachableError, ValidationError
from rapid.perception.detector import Detector
from rapid.perception.lifting import lift_detections
from rapid.perception.memory import ObjectMemory

__all__ = [
    "ScanView",
    "ScanResult",
    "scan_camera_poses",
    "plan_scan_path",
    "arm_in_view",
    "run_scan",
]

_DOWN = np.diag([1.0, -1.0, -1.0])  # optical z along -world z, x along world x


@dataclass(frozen=True)
class ScanView:
    """A planned view: the camera pose wanted and the configuration that reaches it."""

    T_world_camera: np.ndarray
    q: np.ndarray


@dataclass
class ScanResult:
    memory: ObjectMemory
    views: int
    detections_2d: int
    detections_3d: int
    infer_ms: list[float] = field(default_factory=list)
    capture_ms: list[float] = field(default_factory=list)
    unreachable: int = 0


def scan_camera_poses(
    spec: CellSpec,
    *,
    height_m: float = 0.40,
    overlap: float = 0.35,
    margin_m: float = 0.03,
    region_battery: tuple[float, float, float, float] | None = None,
) -> list[np.ndarray]:
    """A serpentine grid of downward-looking camera poses `height_m` above the pack's top.

    region_battery: (x_min, x_max, y_min, y_max) in the `battery` frame (default: the whole top).
    Adjacent footprints overlap by `overlap` of the image so each part is seen at least twice.
    """
    if not 0.0 <= overlap < 0.9:
        raise ValidationError(f"must be in [0, 0.9), got {overlap}", path="overlap")
    K = spec.camera.intrinsics
    if height_m < K.depth_min_m:
        raise ValidationError(
            f"{height_m} m is below the camera's minimum depth {K.depth_min_m} m", path="height_m"
        )
    L, W, H = spec.battery.size_m
    x0, x1, y0, y1 = region_battery or (
        -L / 2 - margin_m,
        L / 2 + margin_m,
        -W / 2 - margin_m,
        W / 2 + margin_m,
    )
    fw = height_m * K.width / K.fx
    fh = height_m * K.height / K.fy
    sx, sy = fw * (1 - overlap), fh * (1 - overlap)
    nx = max(1, math.ceil(max(x1 - x0 - fw, 0) / sx) + 1)
    ny = max(1, math.ceil(max(y1 - y0 - fh, 0) / sy) + 1)
    xs = np.linspace(x0 + fw / 2, x1 - fw / 2, nx) if nx > 1 else np.array([(x0 + x1) / 2])
    ys = np.linspace(y0 + fh / 2, y1 - fh / 2, ny) if ny > 1 else np.array([(y0 + y1) / 2])
    T_wb = spec.T_world_battery()
    poses = []
    for i, x in enumerate(xs):
        for y in ys if i % 2 == 0 else ys[::-1]:
            T_b = np.eye(4)
            T_b[:3, :3] = _DOWN
            T_b[:3, 3] = [x, y, H + height_m]
            poses.append(T_wb @ T_b)
    return poses


def arm_in_view(
    spec: CellSpec, q: np.ndarray, T_world_camera: np.ndarray, link_radius_m: float = 0.06
) -> float:
    """Fraction of sample points along the arm's links (ur_base .. wrist, inflated by
    `link_radius_m`) that fall inside the camera image in front of the pack: 0 = the arm does not
    occlude the view. Uses the robot's own FK only."""
    from rapid.kinematics.fk import forward_kinematics

    K = spec.camera.intrinsics
    frames = forward_kinematics(spec, np.asarray(q, float))
    chain = [frames["ur_base"][:3, 3]] + [frames[f"link{i}"][:3, 3] for i in range(1, 6)]
    pts = np.concatenate(
        [np.linspace(a, b, 12) for a, b in zip(chain[:-1], chain[1:], strict=True)]
    )
    T_cw = np.linalg.inv(T_world_camera)
    pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
    front = pc[:, 2] > 0.02
    if not np.any(front):
        return 0.0
    pc = pc[front]
    u = K.fx * pc[:, 0] / pc[:, 2] + K.cx
    v = K.fy * pc[:, 1] / pc[:, 2] + K.cy
    r = K.fx * link_radius_m / pc[:, 2]
    inside = (u > -r) & (u < K.width + r) & (v > -r) & (v < K.height + r)
    return float(inside.sum()) / len(pts)


def plan_scan_path(
    spec: CellSpec,
    poses: Sequence[np.ndarray],
    q_start: np.ndarray,
    *,
    skip_unreachable: bool = True,
    yaws_rad: Sequence[float] = (0.0, math.pi, math.pi / 2, -math.pi / 2),
) -> tuple[list[ScanView], int]:
    """Joint configurations for each camera pose (GantryIK, nearest to the previous one).

    The camera may turn about its optical axis (`yaws_rad`) and any ranked IK solution may be used:
    the first choice is the cheapest configuration whose own links stay out of the image
    (`arm_in_view`), else the least occluded one. Returns (views, skipped)."""
    from rapid.kinematics import GantryIK

    ik = GantryIK(spec)
    T_cam_tcp = np.linalg.inv(spec.T_tool0_camera()) @ spec.T_tool0_tcp()
    q = np.asarray(q_start, float)
    views: list[ScanView] = []
    skipped = 0
    for k, T in enumerate(poses):
        best = None  # (occlusion, cost, T, q)
        for yaw in yaws_rad:
            Rz = np.eye(4)
            Rz[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
            Tc = T @ Rz
            r = ik.solve(Tc @ T_cam_tcp, q)
            for qi, ci in zip(r.q[:6], r.cost[:6], strict=False):
                occ = arm_in_view(spec, qi, Tc)
                key = (occ > 0.0, occ, float(ci))
                if best is None or key < best[0]:
                    best = (key, Tc, qi)
            if best is not None and not best[0][0]:
                break  # unoccluded at this yaw: keep the cheapest such solution
        if best is None:
            if not skip_unreachable:
                raise UnreachableError(
                    f"scan pose {k} is unreachable: {T[:3, 3].round(3).tolist()}"
                )
            skipped += 1
            continue
        views.append(ScanView(best[1], best[2]))
        q = best[2]
    return views, skipped


def run_scan(
    camera,
    move_to: Callable[[np.ndarray], None],
    views: Sequence[ScanView],
    detector: Detector,
    *,
    memory: ObjectMemory | None = None,
    prompts: Sequence[str] | None = None,
    score_threshold: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ScanResult:
    """Visit each view, capture (`camera.capture()` -> `RGBDFrame`), detect, lift, merge."""
    memory = memory if memory is not None else ObjectMemory()
    res = ScanResult(memory=memory, views=0, detections_2d=0, detections_3d=0)
    for k, view in enumerate(views):
        move_to(view.q)
        t0 = time.perf_counter()
        frame = camera.capture()
        t1 = time.perf_counter()
        dets = detector.detect(frame.color, prompts, score_threshold)
        t2 = time.perf_counter()
        lifted = lift_detections(dets, frame.depth_m, frame.intrinsics, frame.T_world_camera)
        memory.add_many(lifted)
        res.views += 1
        res.detections_2d += len(dets)
        res.detections_3d += len(lifted)
        res.capture_ms.append((t1 - t0) * 1e3)
        res.infer_ms.append((t2 - t1) * 1e3)
        if progress:
            progress(k + 1, len(views))
    return res
