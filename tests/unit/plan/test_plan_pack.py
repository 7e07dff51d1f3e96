"""The pack description: validation (one error per problem, with its path), the generic generator,
the named layouts, plans from descriptions, the schema and the commands (nothing written on
error)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.errors import PlanError
from rapid.plan.io import (
    dumps_pack_toml,
    dumps_plan,
    loads_pack,
    loads_plan,
    pack_from_dict,
    plan_from_dict,
)
from rapid.plan.pack import MIN_FASTENER_SPACING_M
from rapid.plan.pack_cell import cell_for_pack, cell_for_plan, cover_collision_boxes
from rapid.plan.schema import pack_json_schema, plan_json_schema
from rapid.plan.templates import LAYOUTS, ioniq5, plan_for, plan_from_pack, template
from rapid.plan.templates.packs import generic_pack, layout_pack


def _valid() -> dict:
    """A small, valid description (as a JSON document)."""
    return {
        "id": "test_pack",
        "name": "test pack",
        "outline": {"length_m": 1.6, "width_m": 1.0, "height_m": 0.2},
        "cover": {
            "top_z_m": 0.18,
            "flange_z_m": 0.17,
            "flange_width_m": 0.05,
            "panels": [
                {
                    "name": "step",
                    "kind": "step",
                    "region": {"x_min": 0.2, "x_max": 0.7, "y_min": -0.4, "y_max": 0.4},
                    "top_z_m": 0.2,
                }
            ],
        },
        "fastener_types": [
            {"name": "nut", "kind": "nut", "thread": "M8", "torque_nm": 25.0},
            {"name": "screw", "kind": "screw", "drive": "torx"},
        ],
        "fasteners": [
            {"pattern": "rim", "step": "s01", "type": "nut", "inset_m": 0.025, "count": 20},
            {
                "pattern": "grid",
                "step": "s01",
                "type": "screw",
                "region": {"x_min": 0.3, "x_max": 0.6, "y_min": -0.3, "y_max": 0.3},
                "rows": 2,
                "columns": 3,
            },
            {"pattern": "points", "step": "s01", "type": "screw", "points": [[-0.3, 0.0]]},
        ],
        "steps": [
            {"id": "s01", "name": "cover fasteners"},
            {"id": "s02", "name": "cover", "actor": "human", "removes_cover": True},
            {
                "id": "s03",
                "name": "modules",
                "actor": "human",
                "parts": [{"label": "battery module", "kind": "module", "count": 8}],
            },
        ],
        "interior": {"module_grid": [4, 2], "depth_m": 0.05},
    }


def _set(path: str, value):
    def edit(doc: dict) -> None:
        keys = path.replace("[", ".").replace("]", "").split(".")
        node = doc
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if value is _DELETE:
            del node[last]
        elif last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value

    return edit


_DELETE = object()

# (edit, the one path at fault)
BROKEN = [
    (_set("outline.length_m", -1.0), "outline.length_m"),
    (_set("outline.width_m", "1.0"), "outline.width_m"),
    (_set("outline.colour", "red"), "outline.colour"),
    (_set("outline.height_m", float("nan")), "<root>"),
    (_set("cover.flange_z_m", 0.25), "cover.flange_z_m"),
    (_set("cover.panels[0].region.x_max", 0.9), "cover.panels[0].region"),
    (_set("cover.panels[0].region.x_min", 0.8), "cover.panels[0].region"),
    (_set("cover.panels[0].kind", "recess"), "cover.panels[0].top_z_m"),
    (_set("cover.material", {"finish": "chrome"}), "cover.material.finish"),
    (_set("cover.material", {"rgba": [0.1, 0.2, 1.5, 1.0]}), "cover.material.rgba[2]"),
    (
        lambda doc: doc["fastener_types"].append({"name": "nut", "kind": "bolt"}),
        "fastener_types[2].name",
    ),
    (_set("fastener_types[0].kind", "rivet"), "fastener_types[0].kind"),
    (_set("fastener_types[0].thread", "M7"), "fastener_types[0].thread"),
    (_set("fasteners[0].type", "bolt"), "fasteners[0].type"),
    (_set("fasteners[0].step", "s09"), "fasteners[0].step"),
    (_set("fasteners[0].step", "s03"), "fasteners[0].step"),
    (_set("fasteners[0].pitch_m", 0.1), "fasteners[0]"),
    (_set("fasteners[0].inset_m", 0.55), "fasteners[0].inset_m"),
    (_set("fasteners[0].inset_m", 0.6), "fasteners[0].inset_m"),
    (_set("fasteners[1].region.y_max", 0.6), "fasteners[1].region"),
    (_set("fasteners[1].rows", 0), "fasteners[1].rows"),
    (_set("fasteners[2].points", [[0.9, 0.0]]), "fasteners[2].points[0]"),
    (_set("fasteners[2].points", [[0.3, -0.3]]), "fasteners[2].points[0]"),
    (_set("fasteners[2].pattern", "spiral"), "fasteners[2]"),
    (_set("steps[1].id", "s01"), "steps[1].id"),
    (_set("steps[2].removes_cover", True), "steps[2].removes_cover"),
    (_set("steps[2].parts[0].fastener_type", "rivet"), "steps[2].parts[0].fastener_type"),
    (_set("interior.module_grid", [0, 2]), "interior.module_grid[0]"),
    (_set("format", "rapid.pack/2"), "format"),
]


def test_the_valid_description_loads() -> None:
    pack = pack_from_dict(_valid())
    assert len(pack.fastener_positions()) == 20 + 6 + 1
    assert pack.surface_z(0.0, 0.0) == pytest.approx(0.18)  # main panel
    assert pack.surface_z(0.5, 0.0) == pytest.approx(0.2)  # the step
    assert pack.surface_z(0.79, 0.0) == pytest.approx(0.17)  # the flange
    assert pack.surface_z(0.81, 0.0) is None


@pytest.mark.parametrize(("edit", "path"), BROKEN, ids=[p for _, p in BROKEN])
def test_each_problem_is_one_error_with_its_path(edit, path) -> None:
    doc = _valid()
    edit(doc)
    with pytest.raises(PlanError) as exc:
        pack_from_dict(doc, source="pack.toml")
    paths = [p for p, _ in exc.value.errors]
    assert len(paths) == 1, exc.value.errors
    assert paths[0] == path or paths[0].startswith(path), exc.value.errors
    assert "pack.toml" in str(exc.value)


def test_several_problems_are_all_reported_once() -> None:
    doc = _valid()
    doc["fasteners"][0]["type"] = "bolt"
    doc["fasteners"][1]["step"] = "s07"
    doc["cover"]["panels"][0]["top_z_m"] = 0.3
    with pytest.raises(PlanError) as exc:
        pack_from_dict(doc)
    assert sorted(p for p, _ in exc.value.errors) == [
        "cover.panels[0].top_z_m",
        "fasteners[0].type",
        "fasteners[1].step",
    ]
    assert "(and 2 more problem(s))" in str(exc.value)


def test_fasteners_too_close_name_the_second_one() -> None:
    doc = _valid()
    doc["fasteners"][2]["points"] = [[-0.3, 0.0], [-0.3 + MIN_FASTENER_SPACING_M / 2, 0.0]]
    with pytest.raises(PlanError) as exc:
        pack_from_dict(doc)
    ((path, msg),) = exc.value.errors
    assert path == "fasteners[2].points[1]" and "fasteners[2].points[0]" in msg


def test_a_bad_description_inside_a_plan_names_the_plan_path() -> None:
    doc = json.loads(dumps_plan(plan_from_pack(pack_from_dict(_valid()))))
    doc["pack"]["fasteners"][0]["type"] = "bolt"
    with pytest.raises(PlanError) as exc:
        plan_from_dict(doc)
    assert [p for p, _ in exc.value.errors] == ["pack.fasteners[0].type"]


def test_toml_round_trip_and_plan_round_trip() -> None:
    for name in LAYOUTS:
        pack = layout_pack(name)
        assert loads_pack(dumps_pack_toml(pack), toml=True) == pack
        plan = plan_from_pack(pack)
        assert loads_plan(dumps_plan(plan)) == plan


def test_plan_from_a_description() -> None:
    pack = pack_from_dict(_valid())
    plan = plan_from_pack(pack)
    assert [s.id for s in plan.steps] == ["s01", "s02", "s03"]
    assert plan.pack == pack and plan.battery_model == "test_pack"
    s01 = plan.step("s01")
    assert s01.count() == 27 and all(p.pose is not None for p in s01.parts)
    kinds = {p.kind.value for p in s01.parts}
    assert kinds == {"nut", "screw"}
    nut = plan.part("s01.nut01")
    assert nut.fastener.thread.value == "M8" and nut.fastener.torque_nm == 25.0
    for p in s01.parts:  # every pose on the cover's surface there
        x, y, z = p.pose.position.x, p.pose.position.y, p.pose.position.z
        assert z == pytest.approx(pack.surface_z(x, y), abs=1e-6)
    assert [p.id for p in plan.step("s02").parts] == ["s02.top_cover"]
    assert plan.step("s03").count() == 8 and all(p.pose is None for p in plan.step("s03").parts)
    assert plan.step("s02").requires == ["s01"]


def test_generic_is_seeded_and_takes_its_numbers() -> None:
    assert generic_pack(4) == generic_pack(4)
    assert generic_pack(4) != generic_pack(5)
    pack = generic_pack(
        7,
        length_m=1.8,
        width_m=1.2,
        flange_z_m=0.15,
        rim_count=40,
        inner_rows=2,
        inner_columns=4,
        mix={"nut": 1.0},
        panel_heights_m=[0.02],
        recess=False,
    )
    assert pack.outline.length_m == 1.8 and pack.outline.width_m == 1.2
    assert pack.cover.flange_z_m == 0.15
    assert {t.kind for t in pack.fastener_types} == {"nut"}
    rim, inner = pack.fasteners
    assert len(pack.fastener_positions()) == 40 + len(inner.points)
    assert len(inner.points) <= 8
    (panel,) = pack.cover.panels
    assert panel.kind.value == "raised"
    assert panel.top_z_m == pytest.approx(pack.top_z_m + 0.02)
    assert pack.synthetic


def test_generic_mix_shares() -> None:
    pack = generic_pack(3, rim_count=100, inner_rows=0, mix={"screw": 0.5, "nut": 0.3, "bolt": 0.2})
    plan = plan_from_pack(pack)
    kinds = [p.kind.value for p in plan.step("s01").parts]
    assert (kinds.count("screw"), kinds.count("nut"), kinds.count("bolt")) == (50, 30, 20)


@pytest.mark.parametrize("mix", [{"rivet": 1.0}, {"nut": 0.0}, {"nut": -1.0, "screw": 2.0}])
def test_generic_refuses_a_bad_mix(mix) -> None:
    with pytest.raises(PlanError, match="mix"):
        generic_pack(0, mix=mix)


def test_named_layouts_differ_in_size_fasteners_and_cover() -> None:
    ioniq = ioniq5().pack
    packs = [ioniq] + [layout_pack(n) for n in LAYOUTS]
    assert len({p.outline.size_m for p in packs}) == 3
    types = [
        {(t.kind, t.thread, t.drive) for t in p.fastener_types if t.name in _used(p)}
        for p in packs[1:]
    ]
    assert types[0] - types[1] and types[1] - types[0]  # (kind, thread, drive) of their own
    rim = [p.fastener_type(p.fasteners[0].type).kind for p in packs[1:]]
    assert rim == ["bolt", "nut"]
    assert [sorted(k.kind.value for k in p.cover.panels) for p in packs] == [
        [],
        ["raised", "step"],
        ["recess", "recess"],
    ]
    assert not ioniq.synthetic and all(p.synthetic and p.modelled_on for p in packs[1:])
    for p in packs[1:]:
        plan = plan_from_pack(p)
        assert plan.step("s01").count() >= 60


def _used(pack) -> set[str]:
    return {t for _, _, t, _, _ in pack.fastener_positions()}


def test_cell_for_pack_keeps_the_placement() -> None:
    spec = CellSpec.default()
    assert cell_for_plan(spec, ioniq5(spec)) is spec  # the Ioniq 5 agrees with the cell
    assert cell_for_pack(spec, None) is spec
    pack = layout_pack("compact_stepped")
    cell = cell_for_pack(spec, pack)
    assert cell.battery.size_m == (1.6, 1.1, 0.27)
    assert cell.battery.placement == spec.battery.placement
    assert cell.battery.model == pack.id and cell.battery.mass_kg == pack.mass_kg
    assert cell.arm == spec.arm and cell.workspace == spec.workspace


def test_collision_boxes_follow_the_height_profile() -> None:
    pack = layout_pack("long_recessed")
    boxes = cover_collision_boxes(pack)
    rng = np.random.default_rng(0)
    hx, hy = 0.5 * pack.outline.length_m, 0.5 * pack.outline.width_m
    for x, y in rng.uniform([-hx, -hy], [hx, hy], size=(200, 2)):
        tops = [
            c[2] + h[2]
            for c, h in boxes
            if abs(x - c[0]) < h[0] - 1e-9 and abs(y - c[1]) < h[1] - 1e-9
        ]
        if tops:  # not on a cut line
            assert max(tops) == pytest.approx(pack.surface_z(x, y))


def test_schema_validates_descriptions_and_plans_with_them() -> None:
    schema = pack_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    for name in LAYOUTS:
        jsonschema.validate(json.loads(layout_pack(name).model_dump_json()), schema)
    jsonschema.validate(_valid(), schema)
    bad = copy.deepcopy(_valid())
    bad["outline"]["length_m"] = "long"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    jsonschema.validate(json.loads(dumps_plan(template("generic", seed=1))), plan_json_schema())


def test_plan_for_names() -> None:
    assert plan_for("compact_stepped").pack.id == "synthetic_compact_stepped"
    assert plan_for("generic:2") == template("generic", seed=2)
    with pytest.raises(PlanError, match="generic:S needs an integer"):
        plan_for("generic:x")
    with pytest.raises(PlanError, match="no template"):
        plan_for("leaf")


# ---- the commands ------------------------------------------------------------------------------
def test_new_generic_writes_plan_and_description(tmp_path: Path, capsys) -> None:
    out, pack_out = tmp_path / "p.json", tmp_path / "pack.toml"
    args = ["plan", "new", "--template", "generic", "--seed", "3", "--rim-count", "30"]
    assert main([*args, "--inner-rows", "0", "-o", str(out), "--pack-out", str(pack_out)]) == 0
    plan = loads_plan(out.read_bytes())
    assert plan.step("s01").count() == 30
    assert main(["plan", "pack-validate", str(pack_out)]) == 0
    assert "ok: pack 'generic_3'" in capsys.readouterr().out
    again = tmp_path / "again.json"
    assert main(["plan", "new", "--pack", str(pack_out), "-o", str(again)]) == 0
    assert loads_plan(again.read_bytes()) == plan


def test_a_malformed_pack_file_writes_nothing(tmp_path: Path, capsys) -> None:
    doc = _valid()
    doc["fasteners"][0]["type"] = "bolt"
    doc["outline"]["width_m"] = -1.0
    src = tmp_path / "pack.json"
    src.write_text(json.dumps(doc))
    out, pack_out = tmp_path / "plan.json", tmp_path / "pack.toml"
    code = main(["plan", "new", "--pack", str(src), "-o", str(out), "--pack-out", str(pack_out)])
    assert code == 1
    err = capsys.readouterr().err
    assert "no plan written, 1 problem(s)" in err and "outline.width_m" in err
    assert not out.exists() and not pack_out.exists()
    doc["outline"]["width_m"] = 1.0
    src.write_text(json.dumps(doc))
    assert main(["plan", "pack-validate", str(src)]) == 1
    assert "fasteners[0].type: unknown fastener type 'bolt'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--template", "generic", "--mix", "nut"], "--mix"),
        (["--template", "generic", "--mix", "nut=lots"], "--mix"),
        (["--template", "generic", "--panel-heights", "a,b"], "--panel-heights"),
        (["--template", "ioniq5", "--seed", "2"], "--template generic"),
        (["--template", "generic", "--length", "-2"], "outline.length_m"),
        (["--template", "generic", "--rim-count", "0"], "fasteners[0].count"),
    ],
)
def test_bad_generic_numbers_write_nothing(tmp_path: Path, capsys, args, message) -> None:
    out = tmp_path / "p.json"
    assert main(["plan", "new", *args, "-o", str(out)]) == 1
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_toml_syntax_error_is_one_problem(tmp_path: Path, capsys) -> None:
    src = tmp_path / "pack.toml"
    src.write_text("[outline\nlength_m = 1")
    assert main(["plan", "pack-validate", str(src)]) == 1
    assert "not valid TOML" in capsys.readouterr().err


def test_pack_schema_command(capsys) -> None:
    assert main(["plan", "pack-schema"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(pack_json_schema()))
