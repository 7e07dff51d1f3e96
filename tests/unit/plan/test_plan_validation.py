"""Plan validation: hostile inputs are refused with the JSON path at fault, good ones round-trip."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from typing import Any

import pytest

from rapid.errors import PlanError
from rapid.plan import (
    Part,
    PartState,
    Plan,
    dumps_plan,
    load_plan,
    loads_plan,
    plan_from_dict,
    save_plan,
)


def _doc() -> dict[str, Any]:
    return {
        "id": "p1",
        "name": "test plan",
        "steps": [
            {
                "id": "a",
                "name": "cover screws",
                "actor": "robot",
                "parts": [
                    {
                        "id": "a.s1",
                        "label": "screw",
                        "kind": "screw",
                        "pose": {
                            "position": {"x": 0.1, "y": -0.2, "z": 0.16},
                            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                        },
                        "fastener": {"thread": "M8", "torque_nm": 25.0},
                    },
                    {"id": "a.n1", "label": "nut", "kind": "nut"},
                ],
            },
            {
                "id": "b",
                "name": "busbars",
                "actor": "both",
                "hazards": ["high_voltage"],
                "requires": ["a"],
                "parts": [{"id": "b.bb1", "label": "busbar", "kind": "busbar"}],
            },
        ],
    }


def _set(path: list[Any], value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(d: dict[str, Any]) -> None:
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return edit


def _delete(path: list[Any]) -> Callable[[dict[str, Any]], None]:
    def edit(d: dict[str, Any]) -> None:
        node = d
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return edit


P0 = ["steps", 0, "parts", 0]

HOSTILE: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    ("wrong type: number as string", _set([*P0, "pose", "position", "x"], "0.1"), "steps[0].parts[0].pose.position.x"),
    ("wrong type: bool as number", _set([*P0, "confidence"], True), "steps[0].parts[0].confidence"),
    ("wrong type: string as bool", _set([*P0, "is_removed"], "true"), "steps[0].parts[0].is_removed"),
    ("wrong type: float as int", _set(["steps", 1, "manual_workers"], 2.5), "steps[1].manual_workers"),
    ("wrong type: steps not a list", _set(["steps"], {"a": 1}), "steps"),
    ("wrong type: pose a string", _set([*P0, "pose"], "here"), "steps[0].parts[0].pose"),
    ("missing field: part id", _delete([*P0, "id"]), "steps[0].parts[0].id"),
    ("missing field: part label", _delete([*P0, "label"]), "steps[0].parts[0].label"),
    ("missing field: plan name", _delete(["name"]), "name"),
    ("missing field: position", _delete([*P0, "pose", "position"]), "steps[0].parts[0].pose.position"),
    ("missing field: step id", _delete(["steps", 1, "id"]), "steps[1].id"),
    ("non-unit quaternion", _set([*P0, "pose", "orientation", "w"], 2.0), "steps[0].parts[0].pose.orientation"),
    ("zero quaternion", _set([*P0, "pose", "orientation"], {"x": 0, "y": 0, "z": 0, "w": 0}), "steps[0].parts[0].pose.orientation"),
    ("duplicate part id", _set(["steps", 1, "parts", 0, "id"], "a.s1"), "steps[1].parts[0].id"),
    ("duplicate part id, same step", _set([*P0[:-1], 1, "id"], "a.s1"), "steps[0].parts[1].id"),
    ("duplicate step id", _set(["steps", 1, "id"], "a"), "steps[1].id"),
    ("unknown step reference", _set(["steps", 1, "requires"], ["zz"]), "steps[1].requires[0]"),
    ("forward step reference", _set(["steps", 0, "requires"], ["b"]), "steps[0].requires[0]"),
    ("self reference", _set(["steps", 1, "requires"], ["a", "b"]), "steps[1].requires[1]"),
    ("state contradicts is_removed", lambda d: d["steps"][0]["parts"][0].update(state="failed", is_removed=True), "steps[0].parts[0]"),
    ("unknown state", _set([*P0, "state"], "gone"), "steps[0].parts[0].state"),
    ("unknown actor", _set(["steps", 0, "actor"], "cobot"), "steps[0].actor"),
    ("unknown hazard", _set(["steps", 1, "hazards"], ["lava"]), "steps[1].hazards[0]"),
    ("hazard twice", _set(["steps", 1, "hazards"], ["high_voltage", "high_voltage"]), "steps[1]"),
    ("thread not M6..M14", _set([*P0, "fastener", "thread"], "M7"), "steps[0].parts[0].fastener.thread"),
    ("negative torque", _set([*P0, "fastener", "torque_nm"], -5.0), "steps[0].parts[0].fastener.torque_nm"),
    ("fastener on a busbar", _set(["steps", 1, "parts", 0, "fastener"], {"thread": "M6"}), "steps[1].parts[0]"),
    ("confidence above 1", _set([*P0, "confidence"], 1.5), "steps[0].parts[0].confidence"),
    ("extra field", _set([*P0, "colour"], "red"), "steps[0].parts[0].colour"),
    ("extra field in pose", _set([*P0, "pose", "frame"], "world"), "steps[0].parts[0].pose.frame"),
    ("id with spaces", _set([*P0, "id"], "screw 1"), "steps[0].parts[0].id"),
    ("empty id", _set([*P0, "id"], ""), "steps[0].parts[0].id"),
    ("empty label", _set([*P0, "label"], "   "), "steps[0].parts[0].label"),
    ("no steps", _set(["steps"], []), "steps"),
    ("other frame", _set(["frame"], "world"), "frame"),
    ("unknown format", _set(["format"], "rapid.plan/9"), "format"),
    ("huge position", _set([*P0, "pose", "position", "x"], 1e999), None),
    ("position of 2 numbers", _set([*P0, "pose", "position"], [0.1, 0.2]), "steps[0].parts[0].pose.position"),
    ("negative manual time", _set(["steps", 0, "manual_time_s"], -1.0), "steps[0].manual_time_s"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "edit", "path"), HOSTILE, ids=[c[0] for c in HOSTILE])
def test_hostile_plan_is_refused_with_its_path(case: str, edit, path: str | None) -> None:
    doc = _doc()
    edit(doc)
    with pytest.raises(PlanError) as info:
        plan_from_dict(doc)
    err = info.value
    assert err.errors, "every plan error lists its problems"
    paths = [p for p, _ in err.errors]
    if path is not None:
        assert path in paths, f"{case}: expected {path} among {paths}"
        assert path in str(err)
    # the message is readable: path first, then what is wrong
    assert str(err).startswith(err.errors[0][0])


def test_contradiction_names_the_part() -> None:
    doc = _doc()
    doc["steps"][0]["parts"][0].update(state="failed", is_removed=True)
    with pytest.raises(PlanError, match=r"steps\[0\]\.parts\[0\]: is_removed = true contradicts"):
        plan_from_dict(doc)


def test_all_problems_are_listed() -> None:
    doc = _doc()
    doc["steps"][0]["parts"][0]["confidence"] = "x"
    doc["steps"][1]["actor"] = "cobot"
    doc["name"] = 5
    doc["steps"][1]["parts"][0]["id"] = "a.s1"  # and the cross-field rules, in the same pass
    doc["steps"][1]["requires"] = ["zz"]
    with pytest.raises(PlanError) as info:
        plan_from_dict(doc)
    paths = [p for p, _ in info.value.errors]
    assert set(paths) == {
        "steps[0].parts[0].confidence",
        "steps[1].actor",
        "name",
        "steps[1].parts[0].id",
        "steps[1].requires[0]",
    }
    assert len(paths) == 5 and "4 more problem" in str(info.value)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (b"", "line 1 column 1"),
        (b'{"id": "p", ', "line 1 column 13"),
        (b'{"id": NaN}', "NaN"),
        (b'{"id": Infinity}', "Infinity"),
        (b"\xff\xfe{}", "byte 0"),
        (b"[1, 2, 3]", "a plan is a JSON object"),
        (b'"plan"', "a plan is a JSON object"),
        (b"[" * 100_000 + b"]" * 100_000, "not valid JSON"),
        (b'{"id": "p", "name": "n", "steps": []} trailing', "Extra data"),
    ],
)
def test_malformed_json_is_refused(text: bytes, fragment: str) -> None:
    with pytest.raises(PlanError, match=fragment):
        loads_plan(text)


def test_is_removed_alone_sets_the_state_and_state_alone_the_flag() -> None:
    doc = _doc()
    doc["steps"][0]["parts"][1]["is_removed"] = True
    doc["steps"][1]["parts"][0]["state"] = "removed"
    plan = plan_from_dict(doc)
    assert plan.part("a.n1").state == PartState.REMOVED
    assert plan.part("b.bb1").is_removed
    assert plan.part("a.s1").state == PartState.PENDING and not plan.part("a.s1").is_removed


def test_round_trip_file(tmp_path) -> None:
    plan = plan_from_dict(_doc())
    path = save_plan(plan, tmp_path / "sub" / "plan.json")
    assert load_plan(path) == plan
    assert loads_plan(dumps_plan(plan)) == plan
    # the written file is complete: unknown values are explicit nulls
    data = json.loads(path.read_text())
    assert data["steps"][0]["parts"][1]["pose"] is None
    assert data["frame"] == "battery"
    assert not list(tmp_path.glob("sub/.plan.json.*")), "no temporary file left behind"


def test_load_missing_file_names_it(tmp_path) -> None:
    with pytest.raises(PlanError, match="cannot read"):
        load_plan(tmp_path / "nope.json")


def test_queries() -> None:
    plan = plan_from_dict(_doc())
    assert [(s.id, p.id) for s, p in plan.iter_parts()] == [
        ("a", "a.s1"),
        ("a", "a.n1"),
        ("b", "b.bb1"),
    ]
    assert plan.step_of("b.bb1").id == "b"
    assert plan.step("b").needs_confirmation and not plan.step("a").needs_confirmation
    assert plan.part("a.s1").fastener.nominal_torque_nm() == 25.0
    assert plan.count() == 3 and plan.count(PartState.REMOVED) == 0
    with pytest.raises(KeyError, match="no part 'zz'"):
        plan.part("zz")


def test_models_are_immutable() -> None:
    plan = plan_from_dict(_doc())
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen-instance error
        plan.steps[0].parts[0].label = "nut"  # type: ignore[misc]


def test_python_construction_is_cross_checked() -> None:
    part = Part(id="x", label="screw")
    doc = copy.deepcopy(_doc())
    # constructing in Python raises pydantic's error (a ValueError) with the same path and text
    with pytest.raises(ValueError, match=r"steps\[0\]\.parts\[1\]\.id: duplicate part id 'x'"):
        Plan.model_validate({**doc, "steps": [{"id": "a", "name": "A", "parts": [part, part]}]})
