"""The real renderer: metric depth, intrinsics, segmentation, and the world's state on screen."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.plan.templates import ioniq5
from rapid.twin.render import Renderer, deproject, project, scale_intrinsics
from rapid.twin.scan import look_down, scan_poses
from rapid.twin.scene import SceneOptions, TwinScene
from rapid.twin.world import PartState, World, WorldConfig


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


@pytest.fixture(scope="module")
def plan(spec):
    return ioniq5(spec)


@pytest.fixture(scope="module")
def world(spec, plan) -> World:
    # the default config: registration offset and placement errors, so truth != plan
    return World.from_plan(spec, plan, seed=11)


@pytest.fixture(scope="module")
def scene(spec, world) -> TwinScene:
    return TwinScene(spec, world, SceneOptions(offscreen_size=(640, 480), multisample=0))


@pytest.fixture(scope="module")
def renderer(scene):
    with Renderer(scene) as r:
        yield r


def _check_parts(view, truth) -> list[float]:
    """Deprojection error [m] of every part visible at its own true pixel."""
    intr = view.intrinsics
    errors = []
    for pid, part in truth.parts.items():
        if not part.present or part.look == "top cover":
            continue
        u, v, z = project(intr, view.T_world_camera, part.p_world)
        iu, iv = int(round(u)), int(round(v))
        if not (0 <= iu < intr.width and 0 <= iv < intr.height and z > 0):
            continue
        owner = view.owners[view.segmentation[iv, iu]] if view.segmentation[iv, iu] >= 0 else ""
        if owner not in (f"part:{pid}", f"seat:{pid}"):
            continue  # hidden at its pixel (under the cover, behind the robot)
        p = deproject(intr, view.T_world_camera, iu, iv, view.depth_m[iv, iu])
        errors.append(float(np.linalg.norm(p - part.p_world)))
    return errors


def test_depth_deprojected_at_each_visible_part_lands_within_5mm(spec, world, renderer):
    """Done-when: with noise off, the depth at each visible part's pixel, deprojected with the
    spec's intrinsics from the camera pose, is within 5 mm of the part's true position."""
    scan = scan_poses(spec, height_m=0.45, perimeter_only=True)
    truth = world.ground_truth()
    errors: list[float] = []
    for pose in scan.poses[:4]:
        world.set_q(pose.q)
        view = renderer.render(pose.T_world_camera)
        assert view.depth_m.shape == (480, 640) and view.color.shape == (480, 640, 3)
        errors += _check_parts(view, truth)
    assert len(errors) >= 12, f"only {len(errors)} parts visible at their pixel"
    assert max(errors) < 0.005, f"max deprojection error {1000 * max(errors):.2f} mm"
    # the error is the part's own relief (stud, recess), not a frame or scale mistake
    assert np.median(errors) < 0.0025


def test_depth_is_along_the_optical_axis_not_the_ray(spec, world, renderer):
    """A flat panel seen straight down reads the same depth in the centre and the corners."""
    truth = world.ground_truth()
    T_wb = truth.T_world_battery
    top = truth.cover.geometry.top_z
    target = (T_wb @ np.array([-0.2, -0.1, top, 1.0]))[:3]
    T = look_down(target, 0.5)
    T[:3, :3] = T_wb[:3, :3] @ T[:3, :3]  # align with the pack's (registered) axes
    view = renderer.render(T, show_robot=False)
    panel = view.mask("cover")
    d = view.depth_m
    corners = [(2, 2), (2, 637), (477, 2), (477, 637)]
    assert sum(panel[c] for c in corners) >= 3
    # every panel pixel, corners included (33 deg off-axis: a ray length would read 0.6 m), is
    # the panel's distance or that of a stiffening bead 2 mm proud of it (bar the beads' sides)
    gap = np.minimum(np.abs(d[panel] - 0.5), np.abs(d[panel] - 0.498))
    assert np.mean(gap < 2e-4) > 0.995
    for c in corners:
        if panel[c]:
            assert min(abs(d[c] - 0.5), abs(d[c] - 0.498)) < 2e-4, (c, d[c])


def test_principal_point_and_scaled_intrinsics(spec, world, scene):
    """A part lands where `project` says, with an off-centre principal point at a small size."""
    intr = scale_intrinsics(spec.camera.intrinsics, 160, 120)
    shifted = intr.model_copy(update={"cx": intr.cx + 9.0, "cy": intr.cy - 6.0})
    truth = world.ground_truth()
    pid, part = next((k, p) for k, p in truth.parts.items() if p.look == "nut")
    T = look_down(part.p_world + np.array([0.03, -0.02, 0.0]), 0.3)
    for K in (intr, shifted):
        with Renderer(scene, K) as r:
            view = r.render(T, show_robot=False)
        mask = view.mask(f"part:{pid}")
        assert mask.sum() > 5
        v_c, u_c = np.argwhere(mask).mean(axis=0)
        u, v, _ = project(K, T, part.p_world)
        assert abs(u_c - u) < 1.0 and abs(v_c - v) < 1.0, (u_c, v_c, u, v)


def test_segmentation_owners_and_visible_parts(spec, world, renderer):
    scan = scan_poses(spec, height_m=0.45, perimeter_only=True)
    world.set_q(scan.poses[0].q)
    view = renderer.render(scan.poses[0].T_world_camera)
    visible = view.visible_parts(min_pixels=10)
    truth = world.ground_truth()
    assert visible and all(truth.parts[p].present for p in visible)
    assert view.mask("cover").sum() > 0.3 * view.mask("cover").size
    assert set(view.owners[:4]) == {"", "robot", "pack", "cover"}


def test_state_changes_show_in_the_render(spec, plan):
    """A loosened nut rises towards the camera; a removed one leaves its stud; the cover lifted
    off shows what is inside."""
    w = World.from_plan(spec, plan, seed=2, config=WorldConfig.exact())
    sc = TwinScene(spec, w, SceneOptions(offscreen_size=(160, 120), multisample=0))
    intr = scale_intrinsics(spec.camera.intrinsics, 160, 120)
    truth = w.ground_truth()
    pid, nut = next((k, p) for k, p in truth.parts.items() if p.look == "nut")
    T = look_down(nut.p_world, 0.35)
    with Renderer(sc, intr) as r:
        before = r.render(T, show_robot=False)
        w.turn_fastener(pid, 2 * np.pi * 4)  # 4 turns out: 5 mm up
        after = r.render(T, show_robot=False)
        hex_ring = before.mask(f"part:{pid}") & after.mask(f"part:{pid}")
        rise = np.median(before.depth_m[hex_ring] - after.depth_m[hex_ring])
        assert abs(rise - 4 * nut.thread.pitch_m) < 5e-4
        w.set_part_state(pid, PartState.REMOVED)
        gone = r.render(T, show_robot=False)
        assert gone.mask(f"part:{pid}").sum() == 0 and gone.mask(f"seat:{pid}").sum() > 0
        inner = next(p for p in truth.parts.values() if p.under_cover and p.appearance.body)
        Ti = look_down(inner.p_world, 0.35)
        hidden = r.render(Ti, show_robot=False)
        assert hidden.mask(f"part:{inner.part_id}").sum() == 0
        w.remove_cover(force=True)
        shown = r.render(Ti, show_robot=False)
        assert shown.mask(f"part:{inner.part_id}").sum() > 0
        assert shown.mask("cover").sum() == 0
