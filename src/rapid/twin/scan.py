"""Camera poses for scanning the pack, and arm configurations that reach them.

`scan_poses(spec)` tiles the top cover (the spec's nominal pack outline — what the robot knows,
not the twin's truth) with straight-down views at `height_m` above the cover, overlapping by
`overlap`, in a serpentine order along the gantry, and solves each with the closed-form 7-DoF IK
(`rapid.kinematics.GantryIK`) from the previous one. A view the arm cannot take straight down with
its camera yawed 0, 180 or +-90 deg is tilted towards the pack's centre line (up to 30 deg); a
view that still has no solution is left out and reported in `ScanPlan.skipped`.

At the default 0.45 m above the cover a 640 x 480 frame spans about 0.47 x 0.35 m at 0.73 mm per
pixel: an M6 screw head is ~15 px across. Frames: `world`, the camera's optical frame (z forward,
x right, y down); units m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.devices import limits
from rapid.errors import UnreachableError, WorkspaceViolation
from rapid.geometry import invert, rot_x, rot_z

__all__ = [
    "ScanPose",
    "ScanPlan",
    "look_down",
    "camera_to_tcp",
    "solve_camera_pose",
    "scan_poses",
    "overview_pose",
]


@dataclass(frozen=True)
class ScanPose:
    """A view: `T_world_camera` (optical frame), the configuration `q` (7,) that takes it, the
    TCP pose it puts the tool at, and the point on the cover it looks at [m]."""

    T_world_camera: np.ndarray
    q: np.ndarray
    T_world_tcp: np.ndarray
    target_world: np.ndarray


@dataclass(frozen=True)
class ScanPlan:
    """The scan's views in execution order and the grid targets no configuration reached."""

    poses: list[ScanPose]
    height_m: float
    footprint_m: tuple[float, float]
    skipped: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.poses)

    def __iter__(self):
        return iter(self.poses)

    def __getitem__(self, i: int) -> ScanPose:
        return self.poses[i]


def look_down(p_target_world, height_m: float, yaw_rad: float = 0.0) -> np.ndarray:
    """An optical frame `height_m` straight above `p_target_world`, looking down (z = -world z),
    its x axis along world x turned by `yaw_rad` about the vertical."""
    T = rot_z(yaw_rad) @ np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = np.asarray(p_target_world, dtype=float) + (0.0, 0.0, height_m)
    return T


def camera_to_tcp(spec: CellSpec, T_world_camera: np.ndarray) -> np.ndarray:
    """The TCP pose that puts the camera (spec's mount) at `T_world_camera`."""
    return T_world_camera @ invert(spec.T_tool0_camera()) @ spec.T_tool0_tcp()


def solve_camera_pose(
    spec: CellSpec, T_world_camera: np.ndarray, q_current: np.ndarray, ik=None
) -> np.ndarray | None:
    """The best configuration (7,) that puts the camera at `T_world_camera` and respects the joint
    limits and the workspace envelope, or None. `ik`: a `GantryIK` to reuse."""
    if ik is None:
        from rapid.kinematics.gantry import GantryIK

        ik = GantryIK(spec)
    result = ik.solve(camera_to_tcp(spec, T_world_camera), np.asarray(q_current, dtype=float))
    for q in result.q:
        try:
            return limits.check_joints(spec, q, what="scan configuration")
        except WorkspaceViolation:
            continue
    return None


def _footprint(spec: CellSpec, height_m: float) -> tuple[float, float]:
    intr = spec.camera.intrinsics
    return height_m * intr.width / intr.fx, height_m * intr.height / intr.fy


def _views_of(spec: CellSpec, target: np.ndarray, height_m: float, centre_y: float):
    """Candidate camera poses for a target: straight down at 4 yaws, then tilted inwards."""
    for yaw in (0.0, math.pi, math.pi / 2, -math.pi / 2):
        yield look_down(target, height_m, yaw)
    side = 1.0 if target[1] >= centre_y else -1.0
    for tilt_deg in (10.0, 20.0, 30.0):
        tilt = math.radians(tilt_deg)
        for yaw in (0.0, math.pi):
            # look at the target from further in (towards the centre line), tilted outwards
            T = look_down(target, 0.0, yaw)
            s = side if yaw == 0.0 else -side
            T = T @ rot_x(s * tilt)
            T[:3, 3] = target - height_m * T[:3, 2]
            yield T


def scan_poses(
    spec: CellSpec,
    *,
    height_m: float = 0.45,
    overlap: float = 0.25,
    margin_m: float = 0.03,
    perimeter_only: bool = False,
    q_start: np.ndarray | None = None,
) -> ScanPlan:
    """Views tiling the top cover (see the module docstring).

    Args:
        spec: the cell (its nominal pack placement and outline).
        height_m: camera height above the cover's top [m].
        overlap: fraction by which neighbouring footprints overlap, in [0, 0.9].
        margin_m: how far past the outline the tiling reaches [m].
        perimeter_only: keep only views whose footprint covers part of the flange band (where
            the cover's fasteners are).
        q_start: the configuration the scan starts from (default `spec.q_home()`).
    """
    if not 0.0 <= overlap <= 0.9:
        raise WorkspaceViolation(f"overlap {overlap} is outside [0, 0.9]")
    if not height_m > spec.camera.intrinsics.depth_min_m:
        raise WorkspaceViolation(
            f"height {height_m} m is below the camera's minimum depth "
            f"{spec.camera.intrinsics.depth_min_m} m"
        )
    from rapid.kinematics.gantry import GantryIK

    L, W, H = spec.battery.size_m
    T_wb = spec.T_world_battery()
    fw, fh = _footprint(spec, height_m)
    span_x, span_y = L + 2 * margin_m, W + 2 * margin_m

    def centres(span: float, foot: float) -> np.ndarray:
        if span <= foot:
            return np.zeros(1)
        n = int(math.ceil((span - foot) / (foot * (1.0 - overlap)))) + 1
        return np.linspace(-(span - foot) / 2, (span - foot) / 2, n)

    xs, ys = centres(span_x, fw), centres(span_y, fh)
    band = 0.06  # the flange band the perimeter option keeps [m]
    ik = GantryIK(spec)
    q = np.asarray(spec.q_home() if q_start is None else q_start, dtype=float)
    poses: list[ScanPose] = []
    skipped: list[np.ndarray] = []
    for i, x in enumerate(xs):
        for y in ys if i % 2 == 0 else ys[::-1]:
            if perimeter_only:
                inner_x = abs(x) + fw / 2 < L / 2 - band
                inner_y = abs(y) + fh / 2 < W / 2 - band
                if inner_x and inner_y:
                    continue
            target = (T_wb @ np.array([x, y, H, 1.0]))[:3]
            found = None
            for T_cam in _views_of(spec, target, height_m, float(T_wb[1, 3])):
                qs = solve_camera_pose(spec, T_cam, q, ik)
                if qs is not None:
                    found = ScanPose(T_cam, qs, camera_to_tcp(spec, T_cam), target)
                    break
            if found is None:
                skipped.append(target)
                continue
            poses.append(found)
            q = found.q
    if not poses:
        raise UnreachableError(f"no scan view of the cover is reachable at {height_m} m")
    return ScanPlan(poses, height_m, (fw, fh), skipped)


def overview_pose(
    spec: CellSpec,
    *,
    target_battery: tuple[float, float] = (0.78, 0.38),
    height_m: float = 0.7,
    q_start: np.ndarray | None = None,
) -> ScanPose:
    """One reachable view of a quarter of the cover — flange, fasteners, panel — from
    `height_m` above the point `target_battery` (x, y) of the pack's top [m]."""
    L, W, H = spec.battery.size_m
    T_wb = spec.T_world_battery()
    target = (T_wb @ np.array([target_battery[0], target_battery[1], H, 1.0]))[:3]
    q = np.asarray(spec.q_home() if q_start is None else q_start, dtype=float)
    from rapid.kinematics.gantry import GantryIK

    ik = GantryIK(spec)
    for T_cam in _views_of(spec, target, height_m, float(T_wb[1, 3])):
        qs = solve_camera_pose(spec, T_cam, q, ik)
        if qs is not None:
            return ScanPose(T_cam, qs, camera_to_tcp(spec, T_cam), target)
    raise UnreachableError(
        f"no configuration sees battery point {target_battery} from {height_m} m; "
        "try a lower height or a point nearer the pack's centre"
    )
