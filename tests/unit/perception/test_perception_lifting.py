"""Lifting against synthetic depth images with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.cell.spec import CameraIntrinsics, CellSpec
from rapid.errors import ValidationError
from rapid.geometry import rot_x, rot_z, translation
from rapid.perception.detector import Detection2D
from rapid.perception.lifting import camera_pose_from_q, deproject, lift_detection

K = CameraIntrinsics()


def _scene(T_world_camera: np.ndarray, p_top_world: np.ndarray, half_w: float, plate_z: float):
    """Depth of a world plane z = plate_z with a square block whose top face (centre p_top_world,
    half width half_w) stands above it; returns depth (H, W) float32 and the block's edge box."""
    H, W = K.height, K.width
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays_c = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    rays_w = rays_c @ R.T
    depth = np.zeros((H, W))
    # top face of the block: z = p_top[2]
    for z_plane, bounded in ((p_top_world[2], True), (plate_z, False)):
        s = (z_plane - t[2]) / rays_w[..., 2]  # ray parameter == optical depth (ray z_c = 1)
        hit = t + rays_w * s[..., None]
        ok = s > 0
        if bounded:
            ok &= (np.abs(hit[..., 0] - p_top_world[0]) <= half_w) & (
                np.abs(hit[..., 1] - p_top_world[1]) <= half_w
            )
        fill = ok & (depth == 0)
        depth[fill] = s[fill]
    T_cw = np.linalg.inv(T_world_camera)
    corners = np.array([[p_top_world[0] + a * half_w, p_top_world[1] + b * half_w, p_top_world[2]]
                        for a in (-1, 1) for b in (-1, 1)])  # fmt: skip
    pc = corners @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = pc[:, :2] / pc[:, 2:3] * [K.fx, K.fy] + [K.cx, K.cy]
    box = np.array(
        [uv[:, 0].min() + 0.5, uv[:, 1].min() + 0.5, uv[:, 0].max() + 0.5, uv[:, 1].max() + 0.5]
    )
    return depth.astype(np.float32), box


def _looking_down(
    target, tilt_deg: float = 0.0, yaw_deg: float = 0.0, dist: float = 0.4
) -> np.ndarray:
    """Camera `dist` from `target` (slightly off-centre), optical z down (-world z), tilted about
    camera x and yawed about world z."""
    R = (
        rot_z(math.radians(yaw_deg))[:3, :3]
        @ np.diag([1.0, -1.0, -1.0])
        @ rot_x(math.radians(tilt_deg))[:3, :3]
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(target, float) - R[:, 2] * dist + R[:, 0] * 0.02
    return T


@pytest.mark.parametrize(("tilt", "yaw"), [(0.0, 0.0), (15.0, 30.0), (25.0, -120.0)])
def test_lifts_block_top_centre_within_a_millimetre(tilt: float, yaw: float) -> None:
    p_top = np.array([1.02, -0.31, 0.868])
    T = _looking_down(p_top, tilt, yaw)
    depth, box = _scene(T, p_top, 0.008, plate_z=0.86)
    det = lift_detection(Detection2D("nut", box, 0.9), depth, K, T, part_height_m=0.0)
    assert det is not None and det.label == "nut" and det.score == 0.9
    # the centroid is on the block's top face, over its centre (a flat face: no parallax term)
    assert np.linalg.norm(det.p_world - p_top) < 1.0e-3
    assert np.all(det.aabb_min <= det.p_world) and np.all(det.p_world <= det.aabb_max)
    assert np.all(det.aabb_max - det.aabb_min < 0.03)


def test_robust_to_dropouts_and_spikes() -> None:
    rng = np.random.default_rng(3)
    p_top = np.array([0.5, 0.2, 0.80])
    T = _looking_down(p_top, 10.0, 45.0, dist=0.5)
    depth, box = _scene(T, p_top, 0.006, plate_z=0.79)
    clean = lift_detection(Detection2D("screw", box, 0.8), depth, K, T, part_height_m=0.0)
    noisy = depth.copy()
    x1, y1, x2, y2 = (int(c) for c in box)
    patch = noisy[y1:y2, x1:x2]
    patch[rng.random(patch.shape) < 0.4] = 0.0  # 40 % dropouts
    spikes = rng.random(patch.shape) < 0.05
    patch[spikes] = rng.uniform(0.3, 2.5, spikes.sum())  # ghosts at random depths
    lifted = lift_detection(Detection2D("screw", box, 0.8), noisy, K, T, part_height_m=0.0)
    assert clean is not None and lifted is not None
    assert np.linalg.norm(lifted.p_world - p_top) < 1.5e-3
    assert lifted.n_points < clean.n_points


def test_no_depth_gives_none_and_bad_input_is_refused() -> None:
    T = _looking_down([0, 0, 0.6])
    empty = np.zeros((K.height, K.width), np.float32)
    assert (
        lift_detection(Detection2D("nut", np.array([10, 10, 30, 30.0]), 0.5), empty, K, T) is None
    )
    with pytest.raises(ValidationError, match="depth_m"):
        lift_detection(Detection2D("nut", np.array([10, 10, 30, 30.0]), 0.5), empty[:10], K, T)
    with pytest.raises(ValidationError, match="box_xyxy"):
        lift_detection(Detection2D("nut", np.array([30, 10, 10, 30.0]), 0.5), empty, K, T)
    with pytest.raises(ValidationError, match="T_world_camera"):
        lift_detection(Detection2D("nut", np.array([10, 10, 30, 30.0]), 0.5), empty, K, np.eye(3))


def test_deproject_inverts_projection_and_camera_pose_follows_fk() -> None:
    p = np.array([[0.01, -0.02, 0.4], [0.1, 0.05, 0.9]])
    u = p[:, 0] / p[:, 2] * K.fx + K.cx
    v = p[:, 1] / p[:, 2] * K.fy + K.cy
    assert np.allclose(deproject(u, v, p[:, 2], K), p)
    spec = CellSpec.default()
    q = spec.q_home()
    T = camera_pose_from_q(spec, q)
    from rapid.kinematics.fk import forward_kinematics

    assert np.allclose(T, forward_kinematics(spec, q)["tool0"] @ spec.T_tool0_camera())
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    _ = translation  # imported for readers: poses are 4x4 transforms


def test_multipath_ghost_over_most_of_the_part_is_ignored() -> None:
    """A ghost reports 80 % of the fastener 3 cm too deep: the front cluster is still the part."""
    rng = np.random.default_rng(11)
    p_top = np.array([0.7, 0.1, 0.868])
    T = _looking_down(p_top, 8.0, 20.0, dist=0.45)
    depth, box = _scene(T, p_top, 0.007, plate_z=0.86)
    x1, y1, x2, y2 = (int(c) for c in box)
    region = depth[y1 - 4 : y2 + 4, x1 - 4 : x2 + 4]
    hit = rng.random(region.shape) < 0.8
    region[hit] += 0.03
    lifted = lift_detection(Detection2D("nut", box, 0.9), depth, K, T, part_height_m=0.0)
    assert lifted is not None
    assert np.linalg.norm(lifted.p_world - p_top) < 1.5e-3


def test_a_stud_standing_proud_of_a_nut_does_not_lift_the_nut() -> None:
    """The part frame is the nut's top face; the stud in its middle stands 2 mm higher."""
    p_top = np.array([0.3, -0.2, 0.868])
    T = _looking_down(p_top, 0.0, 0.0, dist=0.42)
    depth, box = _scene(T, p_top, 0.0065, plate_z=0.86)
    cu, cv = (box[0] + box[2]) / 2 - 0.5, (box[1] + box[3]) / 2 - 0.5
    r_px = 0.0039 * K.fx / 0.42
    v, u = np.mgrid[0 : K.height, 0 : K.width]
    stud = (u - cu) ** 2 + (v - cv) ** 2 <= r_px**2
    depth[stud] -= 0.002
    lifted = lift_detection(Detection2D("nut", box, 0.9), depth, K, T, part_height_m=0.0)
    assert lifted is not None
    assert abs(lifted.p_world[2] - p_top[2]) < 0.5e-3
    assert np.linalg.norm(lifted.p_world[:2] - p_top[:2]) < 0.5e-3
