"""What is left to do, read from the plan's own parts and their recorded states.

`remaining_work(cell)` answers the agent's `get_remaining_work` tool (and the bridge's
`/plan/get_remaining_work` service) for any plan: the Ioniq 5 template, a generated pack, or one
step of parts imported from the research system's inventory. Nothing in it depends on what the
steps are called. Per step with parts not removed and not skipped, each remaining part is sorted
into one of three groups, decided on values (the step's actor and hazards, the part's kind and
position, the operator's confirmations), as the executor and the safety policy decide them:

- `robot`: a fastener (screw, nut, bolt) the safety policy lets the robot act on now: pass these
  ids to `remove_parts`;
- `waiting`: a fastener of a step that requires an earlier step the robot cannot finish (a human
  step, an unconfirmed hazardous step, parts that are not fasteners): the plan says that step must
  be finished first;
- `not_for_robot`: the rest, grouped by why (`human_step`, `unconfirmed_hazard`,
  `outside_envelope`: the safety policy's codes; `not_a_fastener`: the removal skill takes off
  threaded fasteners only). These are the operator's.

A step's robot parts do not hold back the steps after it: the agent removes them first, in plan
order (as the executor does).
"""

from __future__ import annotations

from typing import Any

from rapid.plan.models import FASTENER_KINDS

__all__ = ["REMAINING_STATES", "NOT_A_FASTENER", "remaining_work"]

REMAINING_STATES = ("pending", "attempting", "failed", "needs_human")
"""The states of a part still to remove: every state but removed and skipped."""

NOT_A_FASTENER = "not_a_fastener"
"""Why a part is not the robot's when the safety policy would allow it: it is no screw, nut or
bolt, and the removal skill (the nut-runner) takes off threaded fasteners only."""

_FASTENERS = frozenset(k.value for k in FASTENER_KINDS)


def remaining_work(cell: Any, step: str | None = None) -> dict[str, Any]:
    """The remaining work of `cell`'s plan (a `CellSession`), every step or only `step`.

    Returns a JSON-ready dict: `plan_id`, `plan_name`, `remaining` (parts not removed and not
    skipped), `robot_part_ids` (every `robot` part in plan order), `waiting`, `not_for_robot`
    (counts) and `steps`: one entry per step of the plan in order, with its id, name, description,
    actor, hazards, `requires` and `remaining`; a step with parts remaining adds `robot_may_act`,
    `robot` (id, label, kind, state, attempts of each), `waiting_on` and `waiting` (part ids), and
    `not_for_robot` (`{code, why, part_ids}` groups).
    """
    plan = cell.plan()
    if step is not None:
        cell.step(step)  # a clear error naming the plan's steps when there is no such step
    by_step: dict[str, list[Any]] = {}
    for p in cell.list_parts(state=list(REMAINING_STATES)):
        by_step.setdefault(p.step_id, []).append(p)
    held_back: set[str] = set()  # steps with remaining parts the robot will not finish
    steps_out: list[dict[str, Any]] = []
    robot_ids: list[str] = []
    n_waiting = n_not = 0
    for st in plan.steps:
        parts = by_step.get(st.id, [])
        entry: dict[str, Any] = {
            "id": st.id,
            "name": st.name,
            "description": st.description,
            "actor": st.actor,
            "hazards": list(st.hazards),
            "requires": list(st.requires),
            "remaining": len(parts),
        }
        if parts:
            entry |= _step_work(cell, st, parts, held_back)
            if entry["waiting"] or entry["not_for_robot"]:
                held_back.add(st.id)
        if step is None or st.id == step:
            steps_out.append(entry)
            if parts:
                robot_ids += [p["id"] for p in entry["robot"]]
                n_waiting += len(entry["waiting"])
                n_not += sum(len(g["part_ids"]) for g in entry["not_for_robot"])
    return {
        "plan_id": plan.id,
        "plan_name": plan.name,
        "remaining": sum(s["remaining"] for s in steps_out),
        "robot_part_ids": robot_ids,
        "waiting": n_waiting,
        "not_for_robot": n_not,
        "steps": steps_out,
    }


def _step_work(cell: Any, st: Any, parts: list[Any], held_back: set[str]) -> dict[str, Any]:
    decision = cell.safety.decide_step(st.id)
    waiting_on = [r for r in st.requires if r in held_back]
    robot: list[dict[str, Any]] = []
    waiting: list[str] = []
    groups: dict[tuple[str, str], list[str]] = {}
    for p in parts:
        if not decision.allowed:
            key = (decision.code.value, decision.reason)
        elif p.kind not in _FASTENERS:
            key = (
                NOT_A_FASTENER,
                f"a {p.kind}, not a screw, nut or bolt: the robot's removal skill takes off "
                "threaded fasteners only; the operator removes it",
            )
        elif waiting_on:
            waiting.append(p.id)
            continue
        else:
            d = cell.safety.decide_part(p.id)
            if not d.allowed:  # e.g. a recorded position outside the workspace envelope
                groups.setdefault((d.code.value, d.reason), []).append(p.id)
                continue
            robot.append(
                {
                    "id": p.id,
                    "label": p.label,
                    "kind": p.kind,
                    "state": p.state,
                    "attempts": p.attempts,
                }
            )
            continue
        groups.setdefault(key, []).append(p.id)
    out: dict[str, Any] = {
        "robot_may_act": decision.allowed,
        "robot": robot,
        "waiting_on": waiting_on,
        "waiting": waiting,
        "not_for_robot": [
            {"code": code, "why": why, "part_ids": ids} for (code, why), ids in groups.items()
        ],
    }
    return out
