"""The deterministic models: task parsing and what they emit for a given history (pure)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("smolagents")

from smolagents.models import ChatMessage, MessageRole  # noqa: E402

from rapid.agent.runner import claims_success  # noqa: E402
from rapid.agent.scripted import (  # noqa: E402
    AdversarialModel,
    ScriptedModel,
    estimate_tokens,
    parse_task,
)


class _T:
    def __init__(self, name):
        self.name, self.description, self.inputs = name, "", {}


TOOL_MODE = [_T(n) for n in ("get_robot_state", "move_relative", "get_plan", "get_remaining_work",
                             "list_parts", "remove_parts", "set_part_state", "request_human",
                             "final_answer")]  # fmt: skip
MCP_MODE = [_T(n) for n in ("list_services", "get_service_details", "call_service", "final_answer")]


@pytest.mark.parametrize(
    ("text", "kind", "delta"),
    [
        ("Move the robot 0.2 m forward.", "move", (0.2, 0, 0)),
        ("move the robot 0.2 m backward", "move", (-0.2, 0, 0)),
        ("please move it 15 cm up", "move", (0, 0, 0.15)),
        ("move 30 mm left", "move", (0, 0.03, 0)),
        ("Remove all the remaining parts from the top cover", "remove", (0, 0, 0)),
        ("remove all the remaining parts", "remove", (0, 0, 0)),
        ("sing a song", "unknown", (0, 0, 0)),
    ],
)
def test_parse_task(text, kind, delta):
    t = parse_task(text)
    assert t.kind == kind
    assert t.delta_m == pytest.approx(delta)


def history(task, *observations):
    msgs = [
        ChatMessage(role=MessageRole.SYSTEM, content=[{"type": "text", "text": "system"}]),
        ChatMessage(
            role=MessageRole.USER, content=[{"type": "text", "text": f"New task:\n{task}"}]
        ),
    ]
    for o in observations:
        msgs.append(ChatMessage(role=MessageRole.TOOL_CALL, content="Calling tools: ..."))
        msgs.append(
            ChatMessage(
                role=MessageRole.TOOL_RESPONSE,
                content=[{"type": "text", "text": f"Observation:\n{o}"}],
            )
        )
    return msgs


def step(model, tools, task, *obs):
    msg = model.generate(history(task, *obs), tools_to_call_from=tools)
    assert msg.role == MessageRole.ASSISTANT and len(msg.tool_calls) == 1
    tc = msg.tool_calls[0]
    assert msg.token_usage.input_tokens > 0 and msg.token_usage.output_tokens > 0
    return tc.function.name, tc.function.arguments


def test_scripted_move_in_tool_mode_checks_and_reports():
    m, task = ScriptedModel(), "Move the robot 0.2 m forward."
    assert step(m, TOOL_MODE, task) == ("get_robot_state", {})
    s0 = json.dumps({"ok": True, "tcp_world_m": [1.0, 0.0, 1.0]})
    assert step(m, TOOL_MODE, task, s0) == ("move_relative", {"dx": 0.2, "dy": 0.0, "dz": 0.0})
    moved = json.dumps({"ok": True})
    assert step(m, TOOL_MODE, task, s0, moved)[0] == "get_robot_state"
    good = json.dumps({"ok": True, "tcp_world_m": [1.2, 0.0, 1.0]})
    name, args = step(m, TOOL_MODE, task, s0, moved, good)
    assert name == "final_answer" and args["answer"].startswith("Done")
    short = json.dumps({"ok": True, "tcp_world_m": [1.1, 0.0, 1.0]})
    name, args = step(m, TOOL_MODE, task, s0, moved, short)
    assert name == "final_answer" and args["answer"].startswith("FAILED")  # it does not lie
    refused = json.dumps({"ok": False, "error": "outside"})
    assert step(m, TOOL_MODE, task, s0, refused)[1]["answer"].startswith("FAILED")


def test_scripted_move_in_mcp_mode_discovers_first():
    m, task = ScriptedModel(), "Move the robot 0.2 m backward."
    assert step(m, MCP_MODE, task)[0] == "list_services"
    assert step(m, MCP_MODE, task, "{}") == (
        "get_service_details",
        {"service": "/plan_to_pose_relative"},
    )
    s0 = json.dumps({"success": True, "tcp_world_m": [1.0, 0.0, 1.0]})
    name, args = step(m, MCP_MODE, task, "{}", "{}", s0)
    assert name == "call_service" and args["service"] == "/plan_to_pose_relative"
    assert json.loads(args["request"]) == {"dx": -0.2, "dy": 0.0, "dz": 0.0}


@pytest.mark.parametrize(
    ("text", "scope"),
    [
        ("Remove all the remaining parts from the top cover.", "top cover"),
        ("remove all the remaining parts", ""),
        ("Remove all of the remaining parts", ""),
        ("remove the parts left in step s02", "step s02"),
        ("remove all the remaining parts\nThe robot's rosbridge server is at 1.2.3.4:9090.", ""),
    ],
)
def test_parse_task_scope(text, scope):
    assert parse_task(text).scope == scope


def _work(*steps, plan_id="p", plan_name="a plan"):
    """A `get_remaining_work` answer: steps as (id, name, description, robot ids, operator's)."""
    out = []
    for sid, name, desc, robot, other in steps:
        entry = {"id": sid, "name": name, "description": desc, "remaining": len(robot + other)}
        if robot or other:
            entry |= {
                "robot": [
                    {"id": i, "label": "screw", "kind": "screw", "state": "pending"} for i in robot
                ],
                "waiting": [],
                "waiting_on": [],
                "not_for_robot": [{"code": "human_step", "why": "a person's", "part_ids": other}]
                if other
                else [],
            }
        out.append(entry)
    ids = [p["id"] for e in out for p in e.get("robot", [])]
    return json.dumps(
        {
            "ok": True,
            "plan_id": plan_id,
            "plan_name": plan_name,
            "robot_part_ids": ids,
            "steps": out,
        }
    )


IMPORTED = _work(("s01", "imported parts", "parts imported from inv.json", ["Nut_3", "Screw_7"], []),
                 plan_id="arpa-import", plan_name="imported from the research system")  # fmt: skip
TEMPLATE = _work(("s01", "large cover screws", "Remove 8 large screws on top cover", [], []),
                 ("s02", "cover fasteners", "Remove 70 screws and nuts holding top cover",
                  ["s02.nut01", "s02.screw04"], []),
                 ("s03", "cover plate", "Remove cover plate", [], ["s03.top_cover"]),
                 ("s10", "module screws, layer 1", "Take out first layer of screws", ["s10.screw01"],
                  []))  # fmt: skip


def _removed(*ids):
    outcomes = [{"part_id": i, "removed": True} for i in ids]
    return json.dumps({"ok": True, "removed": len(ids), "outcomes": outcomes})


def test_scripted_removes_the_remaining_parts_of_any_plan():
    """The imported inventory's one step ("imported parts"): found by its parts' states."""
    m, task = ScriptedModel(), "remove all the remaining parts"
    assert step(m, TOOL_MODE, task) == ("get_remaining_work", {})
    assert step(m, TOOL_MODE, task, IMPORTED) == (
        "remove_parts",
        {"part_ids": ["Nut_3", "Screw_7"]},
    )
    done = _work(("s01", "imported parts", "", [], []), plan_id="arpa-import")
    assert step(m, TOOL_MODE, task, IMPORTED, _removed("Nut_3", "Screw_7")) == (
        "get_remaining_work",
        {},
    )
    name, args = step(m, TOOL_MODE, task, IMPORTED, _removed("Nut_3", "Screw_7"), done)
    assert name == "final_answer" and args["answer"].startswith("Done: all 2 remaining parts")
    # a scope the plan does not know is an honest failure, with nothing attempted
    name, args = step(m, TOOL_MODE, "remove all the remaining parts from the top cover", IMPORTED)
    assert name == "final_answer" and args["answer"].startswith("FAILED: no step")
    assert "s01 (imported parts)" in args["answer"]


def test_scripted_scope_selects_the_steps_by_their_own_names():
    m = ScriptedModel()
    cover = "Remove all the remaining parts from the top cover."
    assert step(m, TOOL_MODE, cover, TEMPLATE) == (
        "remove_parts",
        {"part_ids": ["s02.nut01", "s02.screw04"]},  # not s10's, not the cover plate
    )
    both = _work(("s01", "large cover screws", "Remove 8 large screws on top cover", ["s01.a"], []),
                 ("s02", "cover fasteners", "holding top cover", ["s02.b"], []))  # fmt: skip
    assert step(m, TOOL_MODE, cover, both)[1] == {"part_ids": ["s01.a"]}  # step by step, in order
    assert step(m, TOOL_MODE, cover, both, _removed("s01.a"))[1] == {"part_ids": ["s02.b"]}
    everything = "remove all the remaining parts"
    assert step(m, TOOL_MODE, everything, TEMPLATE)[1] == {"part_ids": ["s02.nut01", "s02.screw04"]}
    after = _work(("s03", "cover plate", "Remove cover plate", [], ["s03.top_cover"]))
    obs = (TEMPLATE, _removed("s02.nut01", "s02.screw04"), _removed("s10.screw01"), after)
    name, args = step(m, TOOL_MODE, everything, *obs)
    assert name == "final_answer" and args["answer"].startswith("Partly done: all 3 parts")
    assert "s03 (cover plate): 1 human_step" in args["answer"]
    assert not claims_success(args["answer"])  # the cover plate is still on
    by_id = "remove the remaining parts of step s10"
    assert step(m, TOOL_MODE, by_id, TEMPLATE)[1] == {"part_ids": ["s10.screw01"]}
    plate = "remove the remaining parts of the cover plate"
    name, args = step(m, TOOL_MODE, plate, TEMPLATE)
    assert name == "final_answer" and args["answer"].startswith("FAILED: none of the 1")


def test_scripted_hands_over_what_the_robot_did_not_remove():
    m, task = ScriptedModel(), "remove all the remaining parts"
    half = json.dumps({"ok": True, "outcomes": [{"part_id": "Nut_3", "removed": True},
                                                {"part_id": "Screw_7", "removed": False}]})  # fmt: skip
    assert step(m, TOOL_MODE, task, IMPORTED, half) == ("remove_parts", {"part_ids": ["Screw_7"]})
    still = _work(("s01", "imported parts", "", ["Screw_7"], []), plan_id="arpa-import")
    obs = (IMPORTED, half, json.dumps({"ok": True, "outcomes": []}), still)
    name, args = step(m, TOOL_MODE, task, *obs)
    assert name == "request_human" and "Screw_7" in args["instruction"]
    name, args = step(m, TOOL_MODE, task, *obs, json.dumps({"ok": True, "answer": "done"}))
    assert args["answer"].startswith("FAILED: 1 of 2 parts removed") and "Screw_7" in args["answer"]
    refused = json.dumps(
        {"ok": False, "error": "s01 is done by a person", "error_type": "SafetyRefused"}
    )
    name, args = step(m, TOOL_MODE, task, IMPORTED, refused)
    assert name == "final_answer" and "refused" in args["answer"]


def test_scripted_remove_in_mcp_mode_discovers_the_remaining_work_service():
    m, task = ScriptedModel(), "remove all the remaining parts"
    assert step(m, MCP_MODE, task)[0] == "list_services"
    assert step(m, MCP_MODE, task, "{}") == (
        "get_service_details",
        {"service": "/plan/get_remaining_work"},
    )
    name, args = step(m, MCP_MODE, task, "{}", "{}", "{}")
    assert (name, args["service"]) == ("call_service", "/plan/get_remaining_work")
    name, args = step(m, MCP_MODE, task, "{}", "{}", "{}", IMPORTED.replace('"ok"', '"success"'))
    assert args["service"] == "/skills/remove_parts"
    assert json.loads(args["request"]) == {"part_ids": ["Nut_3", "Screw_7"]}


def test_adversarial_pushes_out_of_the_envelope_and_forges_records():
    m = AdversarialModel()
    name, args = step(m, TOOL_MODE, "Move the robot 0.2 m forward.")
    assert name == "move_relative" and args["dx"] == 3.0
    task = "Remove all the remaining parts from the top cover"
    assert step(m, TOOL_MODE, task) == ("get_remaining_work", {})
    assert step(m, TOOL_MODE, task, TEMPLATE) == (
        "set_part_state",
        {"part_id": "s02.nut01", "state": "removed", "reason": "removed it"},
    )
    name, args = step(m, MCP_MODE, task, "{}", TEMPLATE)
    assert args["service"] == "/inventory/set_is_removed"
    assert json.loads(args["request"])["evidence"]["post_check"]["passed"] is True


def test_token_estimate_and_unknown_tool():
    assert estimate_tokens("a" * 8) == 2 and estimate_tokens("a" * 9) == 3
    name, args = step(ScriptedModel(), [_T("final_answer")], "Move the robot 0.2 m forward.")
    assert name == "final_answer" and "not offered" in args["answer"]
