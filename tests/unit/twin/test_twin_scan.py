"""Scan views: reachable, checked, and covering the cover (and every cover fastener)."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.errors import WorkspaceViolation
from rapid.kinematics.fk import forward_kinematics
from rapid.plan.templates import ioniq5
from rapid.twin.render import project
from rapid.twin.scan import camera_to_tcp, look_down, overview_pose, scan_poses


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


@pytest.fixture(scope="module")
def full(spec):
    return scan_poses(spec, height_m=0.45)


def _in_view(spec, pose, p_world, margin_px=0) -> bool:
    intr = spec.camera.intrinsics
    u, v, z = project(intr, pose.T_world_camera, p_world)
    return bool(
        z > 0
        and margin_px <= u <= intr.width - 1 - margin_px
        and margin_px <= v <= intr.height - 1 - margin_px
    )


def test_every_view_is_reached_by_its_configuration(spec, full):
    assert len(full) >= 12 and not full.skipped
    for pose in full:
        frames = forward_kinematics(spec, pose.q)
        np.testing.assert_allclose(frames["camera"], pose.T_world_camera, atol=1e-9)
        np.testing.assert_allclose(frames["tcp"], pose.T_world_tcp, atol=1e-9)
        assert spec.within_limits(pose.q)
        assert spec.workspace.contains(pose.T_world_tcp[:3, 3])
        height = pose.T_world_camera[2, 3] - pose.target_world[2]
        assert height == pytest.approx(0.45, abs=0.05)


def test_the_views_tile_the_whole_cover(spec, full):
    L, W, H = spec.battery.size_m
    T_wb = spec.T_world_battery()
    xs, ys = np.linspace(-L / 2, L / 2, 25), np.linspace(-W / 2, W / 2, 15)
    for x in xs:
        for y in ys:
            p = (T_wb @ np.array([x, y, H, 1.0]))[:3]
            assert any(_in_view(spec, pose, p) for pose in full), (x, y)


def test_perimeter_scan_sees_every_cover_fastener_away_from_the_image_border(spec):
    perimeter = scan_poses(spec, height_m=0.45, perimeter_only=True)
    assert len(perimeter) < len(scan_poses(spec, height_m=0.45))
    plan = ioniq5(spec)
    T_wb = spec.T_world_battery()
    for part in plan.step("s02").parts:
        p = (T_wb @ part.pose.matrix())[:3, 3]
        assert any(_in_view(spec, pose, p, margin_px=15) for pose in perimeter), part.id


def test_views_go_in_a_serpentine_along_the_gantry(spec, full):
    x = np.array([pose.target_world[0] for pose in full])
    assert np.all(np.diff(x) >= -1e-9)  # never back along the rail
    steps = [
        np.linalg.norm(b.target_world - a.target_world)
        for a, b in zip(full.poses[:-1], full.poses[1:], strict=True)
    ]
    assert max(steps) < 0.6  # neighbours, no jumps across the pack


def test_overview_and_helpers(spec):
    o = overview_pose(spec)
    np.testing.assert_allclose(forward_kinematics(spec, o.q)["camera"], o.T_world_camera, atol=1e-9)
    T = look_down([1.0, 0.2, 0.86], 0.5, yaw_rad=0.3)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1.0, 0.2, 1.36])
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0)
    T_tcp = camera_to_tcp(spec, o.T_world_camera)
    np.testing.assert_allclose(
        T_tcp @ np.linalg.inv(spec.T_tool0_tcp()) @ spec.T_tool0_camera(),
        o.T_world_camera,
        atol=1e-12,
    )


@pytest.mark.parametrize(
    ("kw", "match"), [({"overlap": 0.95}, "overlap"), ({"height_m": 0.2}, "minimum depth")]
)
def test_bad_scan_parameters_are_refused(spec, kw, match):
    with pytest.raises(WorkspaceViolation, match=match):
        scan_poses(spec, **kw)
