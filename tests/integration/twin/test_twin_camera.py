"""The twin camera (rendered with the real renderer at a reduced size) and `rapid sim snapshot`."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.devices.interfaces import RGBDFrame
from rapid.errors import DeviceNotConnectedError
from rapid.kinematics.fk import forward_kinematics
from rapid.plan.templates import ioniq5
from rapid.twin.camera import TwinCamera
from rapid.twin.render import project, scale_intrinsics
from rapid.twin.scan import scan_poses
from rapid.twin.sensor import SensorConfig
from rapid.twin.world import World, WorldConfig


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


@pytest.fixture(scope="module")
def plan(spec):
    return ioniq5(spec)


@pytest.fixture(scope="module")
def small(spec):
    return scale_intrinsics(spec.camera.intrinsics, 160, 120)


@pytest.fixture(scope="module")
def view_q(spec):
    return scan_poses(spec, height_m=0.45, perimeter_only=True).poses[1].q


def test_capture_is_an_rgbd_frame_at_the_believed_pose(spec, plan, small, view_q):
    world = World.from_plan(spec, plan, seed=1)
    world.set_q(view_q)
    cam = TwinCamera(spec, world, intrinsics=small, sensor=SensorConfig.ideal())
    with pytest.raises(DeviceNotConnectedError):
        cam.capture()
    with cam:
        frame, truth = cam.capture_with_truth()
    assert isinstance(frame, RGBDFrame)
    assert frame.color.shape == (120, 160, 3) and frame.depth_m.shape == (120, 160)
    assert frame.intrinsics == small
    T_fk = forward_kinematics(spec, view_q)["camera"]
    np.testing.assert_allclose(frame.T_world_camera, T_fk, atol=1e-12)
    np.testing.assert_allclose(truth.T_world_camera_true, T_fk, atol=1e-12)  # no hand-eye error
    valid = truth.view.depth_m <= small.depth_max_m
    np.testing.assert_array_equal(frame.depth_m[valid], truth.view.depth_m[valid])
    assert frame.meta["frame_index"] == 0 and cam.frame_index == 1


def test_hand_eye_error_renders_from_the_true_pose(spec, plan, small, view_q):
    cfg = WorldConfig(hand_eye_sigma_m=0.004, hand_eye_sigma_rad=0.01)
    world = World.from_plan(spec, plan, seed=2, config=cfg)
    world.set_q(view_q)
    with TwinCamera(spec, world, intrinsics=small, sensor=SensorConfig.ideal()) as cam:
        frame, truth = cam.capture_with_truth()
    offset = np.linalg.norm(frame.T_world_camera[:3, 3] - truth.T_world_camera_true[:3, 3])
    assert 1e-4 < offset < 0.02
    parts = world.ground_truth().parts
    visible = truth.view.visible_parts(min_pixels=4)
    assert visible
    pid = max(visible, key=visible.get)
    v_c, u_c = np.argwhere(truth.view.mask(f"part:{pid}")).mean(axis=0)
    u, v, _ = project(small, truth.T_world_camera_true, parts[pid].p_world)
    assert abs(u - u_c) < 2.0 and abs(v - v_c) < 2.0  # drawn where the camera truly is


def test_frames_are_seeded(spec, plan, small, view_q):
    def two_frames(seed):
        world = World.from_plan(spec, plan, seed=3)
        world.set_q(view_q)
        with TwinCamera(spec, world, intrinsics=small, seed=seed) as cam:
            return cam.capture(), cam.capture()

    a1, a2 = two_frames(7)
    b1, _ = two_frames(7)
    c1, _ = two_frames(8)
    np.testing.assert_array_equal(a1.depth_m, b1.depth_m)
    np.testing.assert_array_equal(a1.color, b1.color)
    assert not np.array_equal(a1.depth_m, a2.depth_m)  # the next frame draws anew
    assert not np.array_equal(a1.depth_m, c1.depth_m)
    assert (a1.depth_m == 0).any()  # dropouts on the cover


def test_rapid_sim_snapshot_writes_colour_and_depth(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "frame.png"
    assert main(["sim", "snapshot", "-o", str(out), "--seed", "4"]) == 0
    colour = np.asarray(Image.open(out))
    depth = np.asarray(Image.open(tmp_path / "frame_depth.png"))
    assert colour.shape == (480, 640, 3) and depth.shape == (480, 640, 3)
    assert colour.std() > 5 and (depth.sum(axis=2) > 0).mean() > 0.5
    text = capsys.readouterr().out
    assert "parts" in text and "in view" in text
    assert int(text.split("parts")[1].split()[0]) >= 5  # fasteners of the cover in view


@pytest.mark.parametrize("view", ["scan:x", "scan:-1", "top"])
def test_rapid_sim_snapshot_refuses_a_bad_view(tmp_path, capsys, view):
    assert main(["sim", "snapshot", "-o", str(tmp_path / "f.png"), "--view", view]) == 2
    assert "--view" in capsys.readouterr().err
    assert not (tmp_path / "f.png").exists()
