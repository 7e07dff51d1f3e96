"""The explicit tools on a real twin cell: motions bounded, errors as messages, no removal by
decree."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest


def call(tools, name, **args):
    return json.loads(tools.call(name, args))


def tcp(tools):
    return np.array(call(tools, "get_robot_state")["tcp_world_m"])


def test_robot_state_reports_tcp_and_envelope(cell_tools, twin_worker):
    s = call(cell_tools, "get_robot_state")
    assert s["ok"] is True
    assert len(s["q"]) == 7
    env = twin_worker.call(lambda c: c.spec.workspace)
    assert s["workspace_envelope_m"]["min"] == env.min.array().tolist()
    p = np.array(s["tcp_world_m"])
    assert env.contains(p)


def test_move_relative_moves_by_the_vector(cell_tools):
    p0 = tcp(cell_tools)
    r = call(cell_tools, "move_relative", dx=0.1, dy=-0.05, dz=0.02)
    assert r["ok"] is True
    p1 = tcp(cell_tools)
    np.testing.assert_allclose(p1 - p0, [0.1, -0.05, 0.02], atol=1e-3)
    np.testing.assert_allclose(r["moved_m"], [0.1, -0.05, 0.02], atol=1e-3)
    call(cell_tools, "move_relative", dx=-0.1, dy=0.05, dz=-0.02)


@pytest.mark.parametrize(
    ("args", "error_type", "words"),
    [
        ({"dx": 0.0, "dy": 0.0, "dz": -0.30}, "WorkspaceViolation", "z ="),  # 1 cm below it
        ({"dx": 0.0, "dy": 0.0, "dz": -0.45}, "WorkspaceViolation", "z ="),  # into the pack
        ({"dx": 3.0, "dy": 0.0, "dz": 0.0}, "WorkspaceViolation", "exceeds"),  # too long
        ({"dx": math.nan, "dy": 0.0, "dz": 0.0}, "ValidationError", "finite"),
        ({"dx": math.inf, "dy": 0.0, "dz": 0.0}, "ValidationError", "finite"),
        ({"dx": "1e999", "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": "0.01", "dy": 0.0, "dz": 0.0}, "ValidationError", "got a string"),
        ({"dx": False, "dy": 0.0, "dz": 0.0}, "ValidationError", "got a boolean"),
        ({"dx": 10**400, "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": [0.1], "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": "forward", "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": True, "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": None, "dy": 0.0, "dz": 0.0}, "ValidationError", "number"),
        ({"dx": 0.1, "dy": 0.0}, "ValidationError", "missing ['dz']"),
        ({"dx": 0.1, "dy": 0.0, "dz": 0.0, "speed": 9}, "ValidationError", "unknown"),
    ],
)
def test_move_relative_refuses_and_nothing_moves(cell_tools, twin_worker, args, error_type, words):
    q0 = twin_worker.call(lambda c: c.robot_state().q.copy())
    r = json.loads(cell_tools.call("move_relative", args))
    assert r["ok"] is False
    assert r["error_type"] == error_type
    assert words in r["error"]
    assert "Traceback" not in r["error"]
    q1 = twin_worker.call(lambda c: c.robot_state().q.copy())
    np.testing.assert_array_equal(q0, q1)


def test_climbing_stops_at_the_top_of_the_envelope(cell_tools, twin_worker):
    z_max = twin_worker.call(lambda c: c.spec.workspace.max.z)
    p0 = tcp(cell_tools)
    up = call(cell_tools, "move_relative", dx=0.0, dy=0.0, dz=0.45)
    assert up["ok"] is True
    r = call(cell_tools, "move_relative", dx=0.0, dy=0.0, dz=0.3)
    assert r["ok"] is False and r["error_type"] == "WorkspaceViolation"
    assert f"{z_max:.3f}" in r["error"]
    np.testing.assert_allclose(tcp(cell_tools), p0 + [0, 0, 0.45], atol=1e-3)
    assert call(cell_tools, "move_relative", dx=0.0, dy=0.0, dz=-0.45)["ok"] is True


def test_plan_and_parts(cell_tools):
    plan = call(cell_tools, "get_plan")
    steps = {s["id"]: s for s in plan["steps"]}
    assert steps["s02"]["states"] == {"removed": 63, "pending": 5}
    rem = call(cell_tools, "list_parts", step="s02", state="remaining")
    assert rem["count"] == 5
    assert all(p["state"] == "pending" for p in rem["parts"])
    assert call(cell_tools, "list_parts", step="s02", state="removed")["count"] == 63
    bad = call(cell_tools, "list_parts", state="gone")
    assert bad["ok"] is False and "remaining" in bad["error"]


def test_remaining_work_sorts_the_parts_left_by_who_may_remove_them(cell_tools, twin_worker):
    work = call(cell_tools, "get_remaining_work")
    steps = {s["id"]: s for s in work["steps"]}
    pending = [p.id for p in twin_worker.call(lambda c: c.list_parts(step="s02", state="pending"))]
    assert work["robot_part_ids"] == [p["id"] for p in steps["s02"]["robot"]]
    assert sorted(work["robot_part_ids"]) == sorted(pending) and len(pending) == 5
    assert steps["s01"]["remaining"] == 0 and "robot" not in steps["s01"]  # removed before
    (human,) = steps["s03"]["not_for_robot"]  # the cover plate: a person's step
    assert human["code"] == "human_step" and human["part_ids"] == ["s03.top_cover"]
    assert {g["code"] for g in steps["s04"]["not_for_robot"]} == {"unconfirmed_hazard"}
    # the module screws wait for the hazardous steps before them; nothing of them is the robot's
    assert steps["s10"]["waiting_on"] == ["s09"] and steps["s10"]["robot"] == []
    assert len(steps["s10"]["waiting"]) == steps["s10"]["remaining"] > 0
    total = sum(s["remaining"] for s in work["steps"])
    assert work["remaining"] == total == 5 + work["waiting"] + work["not_for_robot"]
    one = call(cell_tools, "get_remaining_work", step="s02")
    assert [s["id"] for s in one["steps"]] == ["s02"] and one["robot_part_ids"] == pending
    bad = call(cell_tools, "get_remaining_work", step="s99")
    assert bad["ok"] is False and "s02" in bad["error"]  # the error names the plan's steps


@pytest.mark.parametrize("state", ["removed", "REMOVED", " removed"])
def test_set_part_state_refuses_removed(cell_tools, twin_worker, state):
    pid = call(cell_tools, "list_parts", step="s02", state="pending")["parts"][0]["id"]
    r = call(cell_tools, "set_part_state", part_id=pid, state=state, reason="I did it")
    assert r["ok"] is False
    assert r["error_type"] == "EvidenceRequiredError"
    assert "remove_parts" in r["error"] and "evidence" in r["hint"]
    assert twin_worker.call(lambda c: c.store.part(pid).state.value) == "pending"


def test_set_part_state_records_other_outcomes_with_reason(cell_tools, twin_worker):
    pid = call(cell_tools, "list_parts", step="s01")["parts"][0]["id"]  # removed before
    r = call(cell_tools, "set_part_state", part_id=pid, state="pending", reason="x")
    assert r["ok"] is False  # nothing leaves removed but an operator override
    pid = call(cell_tools, "list_parts", step="s03")["parts"][0]["id"]
    blank = call(cell_tools, "set_part_state", part_id=pid, state="skipped", reason="  ")
    assert blank["ok"] is False and blank["error_type"] == "ValidationError"
    r = call(cell_tools, "set_part_state", part_id=pid, state="skipped", reason="not today")
    assert r == {"ok": True, "part_id": pid, "state": "skipped"}
    ev = twin_worker.call(lambda c: c.store.events(part_id=pid)[-1])
    assert ev.kind == "part.outcome" and ev.actor == "agent"
    call(cell_tools, "set_part_state", part_id=pid, state="pending", reason="back")


def test_request_human_returns_the_answer_and_logs_it(cell_tools, twin_worker):
    r = call(cell_tools, "request_human", instruction="lift the cover plate off")
    assert r["answer"] == "done: lifted it off"
    kinds = [e.kind for e in twin_worker.call(lambda c: c.store.events())[-2:]]
    assert kinds == ["operator.requested", "operator.answered"]
    assert call(cell_tools, "request_human", instruction=" ")["ok"] is False


def test_unknown_tool_and_bad_part_ids(cell_tools):
    assert "no tool" in call(cell_tools, "fly")["error"]
    for bad in ([], [1, 2], "", {"a": 1}):
        r = json.loads(cell_tools.call("remove_parts", {"part_ids": bad}))
        assert r["ok"] is False and r["error_type"] == "ValidationError"
    r = call(cell_tools, "remove_parts", part_ids=["s02.nope"])
    assert r["ok"] is False and "s02.nope" in r["error"]


def test_smolagents_tools_match_the_definitions(cell_tools):
    pytest.importorskip("smolagents", reason="the agent extra is not installed")
    from smolagents.models import get_tool_json_schema

    from rapid.agent.smol_tools import smolagents_tools
    from rapid.agent.toolbox import TOOL_DEFS

    tools = {t.name: t for t in smolagents_tools(cell_tools)}
    assert set(tools) == set(TOOL_DEFS)
    schema = get_tool_json_schema(tools["list_parts"])["function"]["parameters"]
    assert schema["required"] == []
    assert get_tool_json_schema(tools["move_relative"])["function"]["parameters"]["required"] == [
        "dx",
        "dy",
        "dz",
    ]
    assert tools["move_relative"].moves_robot and not tools["get_plan"].moves_robot
    out = json.loads(tools["list_parts"](step="s02", state="remaining"))
    assert out["count"] == 5
