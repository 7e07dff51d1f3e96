"""The research system's two JSON formats: parsing, hostile input, round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapid.errors import PlanError
from rapid.geometry import Pose
from rapid.plan import Part, PartKind, PartState, Plan, Step
from rapid.plan.arpa import (
    arpa_to_plan,
    loads_arpa,
    parse_arpa,
    plan_to_arpa,
    research_cell_transform,
)
from rapid.plan.templates import ioniq5

PARTS_LIST = {
    "Nut_0": [0.98, 0.53, 0.855],
    "Screw Hole_4": [0.11, -0.62, 0.855],
    "Bolt_0": [0.01, -0.61, 0.856],
}
INVENTORY = {
    "Nut_0": {"location": [0.98, 0.53, 0.855], "is_removed": True},
    "Screw_7": {"location": [0.71, -0.64, 0.856], "is_removed": False},
}


def test_formats_are_recognised() -> None:
    fmt, entries = parse_arpa(PARTS_LIST)
    assert fmt == "parts_list"
    assert [(e.key, e.label, e.index) for e in entries] == [
        ("Nut_0", "nut", 0),
        ("Screw Hole_4", "screw hole", 4),
        ("Bolt_0", "bolt", 0),
    ]
    fmt, entries = parse_arpa(INVENTORY)
    assert fmt == "inventory" and [e.is_removed for e in entries] == [True, False]


@pytest.mark.parametrize(
    ("doc", "path"),
    [
        ([], "<root>"),
        ({}, "<root>"),
        ({"nut": [0, 0, 0]}, "'nut'"),
        ({"Nut_x": [0, 0, 0]}, "'Nut_x'"),
        ({"_1": [0, 0, 0]}, "'_1'"),
        ({"Nut_0": [0, 0]}, "Nut_0"),
        ({"Nut_0": [0, "0", 0]}, "Nut_0[1]"),
        ({"Nut_0": [0, 0, True]}, "Nut_0[2]"),
        ({"Nut_0": [0, 0, 1e9]}, "Nut_0[2]"),
        ({"Nut_0": "here"}, "Nut_0"),
        ({"Nut_0": [0, 0, 0], "Nut_1": {"location": [0, 0, 0]}}, "Nut_1"),
        ({"Nut_0": {"location": [0, 0, 0], "is_removed": "yes"}}, "Nut_0.is_removed"),
        ({"Nut_0": {"is_removed": True}}, "Nut_0.location"),
        ({"Nut_0": {"location": [0, 0, 0], "colour": 1}}, "Nut_0.colour"),
        ({"Nut_0": {"location": [0, 0, None]}}, "Nut_0.location[2]"),
    ],
)
def test_hostile_arpa_input(doc, path) -> None:
    with pytest.raises(PlanError) as info:
        parse_arpa(doc)
    assert info.value.path == path


@pytest.mark.parametrize(
    "text",
    ['{"Nut_0": [0, 0, 0], "Nut_0": [1, 1, 1]}', '{"Nut_0": [NaN, 0, 0]}', '{"Nut_0": [0, 0, 0]'],
)
def test_hostile_arpa_text(text) -> None:
    with pytest.raises(PlanError):
        loads_arpa(text)


@pytest.mark.parametrize("doc", [PARTS_LIST, INVENTORY])
@pytest.mark.parametrize("transform", ["research", "identity"])
def test_round_trip_arpa_plan_arpa(doc, transform) -> None:
    T = research_cell_transform() if transform == "research" else np.eye(4)
    fmt, entries = parse_arpa(doc)
    plan = arpa_to_plan(entries, T)
    out, skipped = plan_to_arpa(plan, T, fmt)
    assert not skipped
    assert list(out) == list(doc)
    for key, value in doc.items():
        p = value if fmt == "parts_list" else value["location"]
        q = out[key] if fmt == "parts_list" else out[key]["location"]
        assert np.allclose(p, q, atol=1e-12)
        if fmt == "inventory":
            assert out[key]["is_removed"] == value["is_removed"]
    if fmt == "inventory":
        assert plan.part("Nut_0").state == PartState.REMOVED
    assert plan.part("Screw_Hole_4" if fmt == "parts_list" else "Screw_7").kind in (
        PartKind.OTHER,
        PartKind.SCREW,
    )


def test_research_scan_lands_in_the_battery_frame() -> None:
    from rapid.plan.arpa import read_research_scan

    entries = list(read_research_scan())
    plan = arpa_to_plan(entries, research_cell_transform(0.16))
    assert plan.count() == 100
    z = np.array([p.pose.position.z for p in plan.parts()])
    assert abs(np.median(z) - 0.16) < 1e-9


def test_export_template_skips_unregistered_parts() -> None:
    plan = ioniq5()
    doc, skipped = plan_to_arpa(plan, research_cell_transform(), "inventory", ["s01", "s02"])
    assert len(doc) == 75 and skipped == ["s01.large_screw08"]
    assert all(set(v) == {"location", "is_removed"} for v in doc.values())
    # generated keys follow the research system's Label_n form, numbered per label
    assert {"Screw_0", "Nut_0", "Nut_26", "Large Screw_6"} <= set(doc)
    # and read back in with the same transform, they land where the template put them
    plan2 = arpa_to_plan(
        list(parse_arpa(json.loads(json.dumps(doc)))[1]), research_cell_transform()
    )
    a = np.array([p.pose.position.array() for p in plan.step("s02").parts])
    b = np.array([plan2.part(f"Screw_{i}").pose.position.array() for i in range(41)])
    assert np.allclose(a[:41], b, atol=1e-12)
    with pytest.raises(PlanError, match="unknown step"):
        plan_to_arpa(plan, np.eye(4), "inventory", ["s99"])


def test_export_numbers_parts_without_arpa_ids() -> None:
    parts = [
        Part(id="a", label="orange cover", pose=Pose.from_xyz(0, 0, 0)),
        Part(id="Nut_3", label="nut", kind="nut", pose=Pose.from_xyz(0, 0, 0)),
        Part(id="b", label="nut", kind="nut", pose=Pose.from_xyz(1, 0, 0)),
        Part(id="c", label="M8 screw!", kind="screw", pose=Pose.from_xyz(1, 0, 0)),
    ]
    plan = Plan(id="x", name="x", steps=[Step(id="s", name="s", parts=parts)])
    doc, _ = plan_to_arpa(plan, np.eye(4), "parts_list")
    assert list(doc) == ["Orange Cover_0", "Nut_3", "Nut_0", "M8 Screw_0"]
    parse_arpa(doc)  # and the research system's format accepts them
