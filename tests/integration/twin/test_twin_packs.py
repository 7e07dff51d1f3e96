"""The twin follows the pack description: the Ioniq 5's world is what it was before descriptions,
other packs get their outline, flange, panels, material and interior; the real renderer and
MuJoCo's ray caster see the profile."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.plan.pack_cell import cell_for_plan
from rapid.plan.templates import ioniq5, template
from rapid.twin.frames import twin_frames
from rapid.twin.scene import SceneOptions, TwinScene
from rapid.twin.world import World, WorldConfig


def _same_truth(a: World, b: World) -> None:
    ta, tb = a.ground_truth(), b.ground_truth()
    assert ta.cover.geometry == tb.cover.geometry
    assert list(ta.parts) == list(tb.parts)
    for pid, p in ta.parts.items():
        q = tb.parts[pid]
        assert np.array_equal(p.T_world_part, q.T_world_part), pid
        assert p.appearance == q.appearance and p.under_cover == q.under_cover


def test_the_ioniq5_description_builds_the_world_it_built_before() -> None:
    spec = CellSpec.default()
    plan = ioniq5(spec)
    assert plan.pack is not None and plan.pack.id == spec.battery.model
    bare = plan.model_copy(update={"pack": None})  # a plan from before descriptions
    for seed in (0, 7):
        _same_truth(World.from_plan(spec, plan, seed=seed), World.from_plan(spec, bare, seed=seed))
    a = TwinScene(spec, World.from_plan(spec, plan), SceneOptions(robot=False))
    b = TwinScene(spec, World.from_plan(spec, bare), SceneOptions(robot=False))
    assert a.model.ngeom == b.model.ngeom
    assert np.array_equal(a.model.geom_size, b.model.geom_size)
    assert np.array_equal(a.model.geom_pos, b.model.geom_pos)
    assert np.array_equal(a.model.mat_rgba, b.model.mat_rgba)


@pytest.mark.parametrize("name", ["compact_stepped", "long_recessed"])
def test_fasteners_sit_on_their_panel(name: str) -> None:
    plan = template(name)
    pack = plan.pack
    spec = cell_for_plan(CellSpec.default(), plan)
    world = World.from_plan(spec, plan, seed=3, config=WorldConfig.exact())
    truth = world.ground_truth()
    g = truth.cover.geometry
    assert (g.length_m, g.width_m) == (pack.outline.length_m, pack.outline.width_m)
    assert g.flange_z == pack.cover.flange_z_m and len(g.panels) == len(pack.cover.panels)
    T_bw = np.linalg.inv(truth.T_world_battery)
    on_cover = [p for p in truth.parts.values() if p.step_id == "s01"]
    assert len(on_cover) == plan.step("s01").count()
    for p in on_cover:
        x, y, z_top = (T_bw @ p.T_world_seat)[:3, 3]
        assert not p.under_cover and p.is_fastener
        # the head stands on the description's surface there, not in it nor above it
        assert z_top - p.appearance.height_m == pytest.approx(pack.surface_z(x, y), abs=1e-6)
        assert g.surface_z(x, y) == pytest.approx(pack.surface_z(x, y))
    inside = [p for p in truth.parts.values() if p.look == "battery module"]
    nx, ny = pack.interior.module_grid
    assert len(inside) >= nx * ny and all(p.under_cover for p in inside)
    # every fastener of the cover holds it: lifting it is refused until they are out
    with pytest.raises(Exception, match="fasteners still hold the cover"):
        world.remove_cover()


def test_the_scene_draws_the_profile_and_the_material() -> None:
    plan = template("long_recessed")
    pack = plan.pack
    spec = cell_for_plan(CellSpec.default(), plan)
    world = World.from_plan(spec, plan, seed=0, config=WorldConfig.exact())
    scene = TwinScene(spec, world, SceneOptions(robot=False))
    T_wb = world.ground_truth().T_world_battery
    down = np.array([0.0, 0.0, -1.0])
    # straight down from 0.5 m above the table: the main panel, the recessed channel (between
    # its nuts), the flange; each at the description's height
    for x, y in [(-0.5, 0.3), (-0.5, 0.0), (0.5, 0.0), (0.3, 0.68), (0.94, 0.0)]:
        p = (T_wb @ np.array([x, y, 0.5, 1.0]))[:3]
        d = scene.ray_pack(p, down)
        assert d is not None
        assert 0.5 - d == pytest.approx(pack.surface_z(x, y), abs=5e-4), (x, y)
    rgba = np.round(np.asarray(pack.cover.material.rgba), 3)
    assert any(np.allclose(m, rgba, atol=1e-3) for m in scene.model.mat_rgba)
    # the table follows the pack's outline
    table = scene.model.geom("table")
    assert table.size[0] == pytest.approx(0.5 * pack.outline.length_m + 0.10)


def test_frames_of_a_layout_are_labelled() -> None:
    plan = template("compact_stepped")
    frames = list(twin_frames(4, seed=2, plan=plan, cover_off_fraction=0.0))
    labels = {lab for f in frames for lab in f.labels}
    assert len(frames) == 4 and labels and labels <= {"bolt", "screw", "nut"}
    assert sum(len(f.labels) for f in frames) >= 4


def test_frames_can_draw_a_new_pack_model_per_pack() -> None:
    from rapid.plan.templates.packs import generic_plan

    frames = list(
        twin_frames(4, seed=1, plan=generic_plan, views_per_pack=2, cover_off_fraction=0.0)
    )
    assert [f.seed for f in frames] == [1000, 1000, 1001, 1001]
    assert sum(len(f.labels) for f in frames) >= 2


def test_fastener_heads_follow_their_thread_size() -> None:
    plan = template("long_recessed")  # M8 stud nuts on the rim, M6 nuts in the channel
    spec = cell_for_plan(CellSpec.default(), plan)
    parts = World.from_plan(spec, plan, seed=0).ground_truth().parts
    rim = [p.appearance.radius_m for pid, p in parts.items() if "stud_nut" in pid]
    channel = [p.appearance.radius_m for pid, p in parts.items() if "channel_nut" in pid]
    assert np.median(channel) == pytest.approx(0.75 * np.median(rim), rel=0.02)
    ioniq = World.from_plan(CellSpec.default(), ioniq5()).ground_truth().parts
    assert ioniq["s02.nut01"].appearance.radius_m == pytest.approx(np.median(rim), rel=0.02)


def test_a_training_split_from_generated_packs(tmp_path) -> None:
    from rapid.errors import PlanError
    from rapid.twin.dataset import pack_models, write_twin_split

    n = write_twin_split(tmp_path, 2, seed=5, split="val", tiles=False, packs="generic")
    assert n == 2 and len(list((tmp_path / "labels" / "val").glob("*.txt"))) == 2
    assert pack_models("mixed")(4).pack.id == "hyundai_ioniq5"
    assert pack_models("mixed")(5).pack.id == "generic_5"
    with pytest.raises(PlanError, match="no template"):
        pack_models("leaf")
