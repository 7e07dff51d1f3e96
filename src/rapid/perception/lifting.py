"""2D-to-3D lifting: a detection box plus the aligned depth image -> a 3D detection in `world`.

Pixel conventions: boxes are in edge coordinates (pixel column u spans [u, u + 1), as YOLO and the
dataset labels use); the pinhole model puts pixel centres at integer (u, v) (the OpenCV / RealSense
convention, and the twin's renderer), so a box point x in edge coordinates is x - 0.5 in pinhole
coordinates, and the ray through pinhole point (u, v) in the colour optical frame is
((u - cx) / fx, (v - cy) / fy, 1). Depth is metric along the optical axis, 0 where there is no return.

Robustness: dropouts (0 / non-finite / outside the sensor range) are ignored; the part's depth is the
median over a ring of the box (`ring`, in units of the box's half size: the part's top face fills
it, the background fills the corners, and the very centre is often a stud standing proud of a nut
or a socket recess);
points farther than `max(k * 1.4826 * MAD, min_band_m)` from it are outliers. Multipath ghosts
(the IR projector's false returns, always too deep) are handled by preferring a depth cluster with
at least `front_support` of the valid pixels when it lies more than `ghost_gap_m` in front of the
median. The centroid is the ray
through the box centre at that median depth (insensitive to which pixels dropped out); the
axis-aligned box is the 2nd-98th percentile extent of the inlier points in `world`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CameraIntrinsics, CellSpec
from rapid.errors import ValidationError
from rapid.perception.detector import Detection2D

PART_HEIGHT_M: dict[str, float] = {
    "nut": 0.008,
    "screw": 0.004,
    "bolt": 0.0095,
    "interior screw": 0.0035,
}
"""How far a part's top face stands above its seat [m] (M8 flange nut, M6 button head, M10 flange
bolt, M5 pan head); used for the parallax correction. Unlisted labels: 0."""

__all__ = ["Detection3D", "lift_detection", "lift_detections", "deproject", "camera_pose_from_q"]


@dataclass
class Detection3D:
    """A detection in the world frame.

    label: text; p_world: (3,) centroid [m]; aabb_min / aabb_max: (3,) axis-aligned box in `world`
    [m]; score: detector confidence; n_points: inlier depth pixels; points_world: (K, 3) a subsample
    of the inlier points (for point-overlap association); box_xyxy: the 2D box it came from [px].
    """

    label: str
    p_world: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    score: float
    n_points: int
    points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_xyxy: np.ndarray | None = None


def camera_pose_from_q(spec: CellSpec, q: np.ndarray) -> np.ndarray:
    """`T_world_camera` (colour optical frame) from the arm + gantry joints `q` at capture time."""
    from rapid.kinematics.fk import forward_kinematics

    return forward_kinematics(spec, np.asarray(q, dtype=float))["camera"]


def deproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: CameraIntrinsics) -> np.ndarray:
    """Image points (u, v) [px, continuous] at optical depth z [m] -> (N, 3) points in `camera`."""
    x = (np.asarray(u, float) - K.cx) / K.fx * z
    y = (np.asarray(v, float) - K.cy) / K.fy * z
    return np.stack([x, y, np.asarray(z, float)], axis=-1)


def _check_inputs(depth_m: np.ndarray, K: CameraIntrinsics, T_world_camera: np.ndarray) -> None:
    if depth_m.shape != (K.height, K.width):
        raise ValidationError(
            f"needs shape ({K.height}, {K.width}) to match the intrinsics, got {depth_m.shape}",
            path="depth_m",
        )
    T = np.asarray(T_world_camera, float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValidationError("needs a finite 4x4 transform", path="T_world_camera")


def lift_detection(
    det: Detection2D,
    depth_m: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_camera: np.ndarray,
    *,
    ring: tuple[float, float] = (0.4, 0.8),
    mad_k: float = 3.0,
    min_band_m: float = 0.004,
    min_points: int = 4,
    front_support: float = 0.10,
    ghost_gap_m: float = 0.012,
    part_height_m: float | None = None,
    max_sample_points: int = 64,
    rng: np.random.Generator | None = None,
) -> Detection3D | None:
    """Lift one 2D detection; None when the box holds fewer than `min_points` valid depths."""
    _check_inputs(depth_m, intrinsics, T_world_camera)
    K = intrinsics
    x1, y1, x2, y2 = (float(c) for c in det.box_xyxy)
    if not (x2 > x1 and y2 > y1):
        raise ValidationError(f"needs x2 > x1 and y2 > y1, got {det.box_xyxy}", path="box_xyxy")
    u0, u1 = max(int(np.floor(x1)), 0), min(int(np.ceil(x2)), K.width)
    v0, v1 = max(int(np.floor(y1)), 0), min(int(np.ceil(y2)), K.height)
    if u1 <= u0 or v1 <= v0:
        return None
    patch = depth_m[v0:v1, u0:u1].astype(np.float64)
    valid = np.isfinite(patch) & (patch >= K.depth_min_m) & (patch <= K.depth_max_m)
    if valid.sum() < min_points:
        return None
    # Median depth from the centre of the box (robust to background in the corners).
    cu, cv = (x1 + x2) / 2 - 0.5, (y1 + y2) / 2 - 0.5  # pinhole coordinates of the box centre
    hw, hh = max((x2 - x1) / 2, 1.0), max((y2 - y1) / 2, 1.0)
    uu = np.arange(u0, u1, dtype=np.float64)  # pixel centres
    vv = np.arange(v0, v1, dtype=np.float64)
    r = np.hypot((uu - cu)[None, :] / hw, (vv - cv)[:, None] / hh)
    centre = (r >= ring[0]) & (r <= ring[1]) & valid
    ref = patch[centre] if centre.sum() >= min_points else patch[valid]
    z_med = float(np.median(ref))
    # Multipath ghosts report a fastener centimetres too deep; real surfaces are never behind it.
    # If a well-supported depth cluster lies `ghost_gap_m` in front of the median, it is the part.
    z_all = np.sort(patch[valid])
    support = max(min_points, int(front_support * z_all.size))
    window = 2.0 * min_band_m  # a tilted face spans a few mm of depth; ghosts are >= 2 cm deeper
    n_win = np.searchsorted(z_all, z_all + window, side="right") - np.arange(z_all.size)
    first = np.flatnonzero(n_win >= support)
    if first.size:
        i0 = int(first[0])
        front = z_all[i0 : i0 + int(n_win[i0])]
        z_front = float(np.median(front))
        if z_med - z_front > ghost_gap_m:
            z_med = z_front
            ref = front
    mad = float(np.median(np.abs(ref - z_med)))
    band = max(mad_k * 1.4826 * mad, min_band_m)
    inl = valid & (np.abs(patch - z_med) <= band)
    n = int(inl.sum())
    if n < min_points:
        return None
    vi, ui = np.nonzero(inl)
    pts_cam = deproject(uu[ui], vv[vi], patch[vi, ui], K)
    T = np.asarray(T_world_camera, float)
    pts_world = pts_cam @ T[:3, :3].T + T[:3, 3]
    # Parallax: seen obliquely, a part's box also spans its near side, so the box centre is the
    # image of its axis at mid-height, not of its top face. Intersect the centre ray there and
    # step up to the top face (parts stand on a surface whose normal is world z).
    h = float(part_height_m if part_height_m is not None else PART_HEIGHT_M.get(det.label, 0.0))
    down_depth = -float(T[2, 2])  # depth change per metre moved down in `world`
    z_mid = z_med + 0.5 * h * down_depth
    p_cam = deproject(np.array([cu]), np.array([cv]), np.array([z_mid]), K)[0]
    p_world = T[:3, :3] @ p_cam + T[:3, 3]
    p_world[2] += 0.5 * h
    lo = np.percentile(pts_world, 2, axis=0)
    hi = np.percentile(pts_world, 98, axis=0)
    lo = np.minimum(lo, p_world)
    hi = np.maximum(hi, p_world)
    if n > max_sample_points:
        rng = rng or np.random.default_rng(0)
        sample = pts_world[rng.choice(n, max_sample_points, replace=False)]
    else:
        sample = pts_world
    return Detection3D(
        label=det.label,
        p_world=p_world,
        aabb_min=lo,
        aabb_max=hi,
        score=float(det.score),
        n_points=n,
        points_world=sample,
        box_xyxy=np.asarray(det.box_xyxy, float).copy(),
    )


def lift_detections(
    dets: list[Detection2D],
    depth_m: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_camera: np.ndarray,
    **kwargs,
) -> list[Detection3D]:
    """Lift each detection; those without enough valid depth are dropped."""
    out = []
    for d in dets:
        r = lift_detection(d, depth_m, intrinsics, T_world_camera, **kwargs)
        if r is not None:
            out.append(r)
    return out
