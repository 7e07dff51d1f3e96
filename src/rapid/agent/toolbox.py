"""The explicit tools an agent drives the cell with (the paper's Tool mode).

`CellTools` wraps a `CellWorker` (which owns the `rapid.skills.CellSession`) in a few typed tools a
language model can act on. Each tool returns JSON text; an error comes back as a message
(`{"ok": false, "error": ..., "error_type": ...}`), never as a traceback, so the model can read it
and change course. The same tools back the smolagents `Tool` objects (`rapid.agent.smol_tools`)
and the MCP server's `tools` profile (`rapid.agent.mcp_server`); `TOOL_DEFS` carries what each one
takes and whether it moves the robot.

Evidence-only world state (DESIGN.md principle 3): no tool sets a part `removed`. `remove_parts`
runs the removal skill, and the store alone records `removed` from the skill's sensor evidence;
`set_part_state` refuses `removed` and says why.

Frames and units: `world` (x along the gantry rail = forward, y to the left, z up), metres.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rapid import bounds
from rapid.agent.work import REMAINING_STATES, remaining_work
from rapid.agent.worker import CellWorker
from rapid.errors import RapidError, ValidationError
from rapid.skills.safety import SafetyRefused
from rapid.skills.session import MAX_INSTRUCTION_CHARS, RECORDABLE_STATES

__all__ = [
    "CellTools",
    "ParamDef",
    "ToolDef",
    "TOOL_DEFS",
    "REMAINING_STATES",
    "ok",
    "error_message",
]

AGENT_STATES = RECORDABLE_STATES
"""States an agent may record on a part (`set_part_state`); never `removed` or `attempting`."""


@dataclass(frozen=True)
class ParamDef:
    """One argument of a tool: JSON type (`string`, `number`, `integer`, `array`, `object`), the
    description a model reads, and whether it may be omitted (null)."""

    type: str
    description: str
    nullable: bool = False
    items: str | None = None


@dataclass(frozen=True)
class ToolDef:
    """What a tool is: its name, the description a model reads, its arguments, and its safety
    annotations (`moves_robot`: it may command a motion; `read_only`: it changes nothing)."""

    name: str
    description: str
    params: dict[str, ParamDef] = field(default_factory=dict)
    moves_robot: bool = False
    read_only: bool = True
    destructive: bool = False


def ok(**data: Any) -> str:
    """A successful tool result as JSON text."""
    return json.dumps({"ok": True, **data}, default=_jsonable)


def error_message(exc: BaseException) -> str:
    """An error as the JSON text a model reads: the message, its type and what to do."""
    hint = {
        "WorkspaceViolation": "choose a smaller or different move that stays inside the envelope",
        "UnreachableError": "choose a target the arm can reach",
        "EvidenceRequiredError": "call remove_parts: the removal skill records removals from "
        "sensor evidence",
        "StoreError": "check the ids with list_parts / get_plan",
        "StopRequested": "the operator stopped the run; do not continue",
        "SafetyRefused": "the robot may not act on these parts: leave a human step to the "
        "operator (request_human); a hazardous step needs an operator's confirmation, which "
        "only a person gives (console or `rapid confirm`), never a tool",
    }.get(type(exc).__name__, "")
    body: dict[str, Any] = {"ok": False, "error": str(exc), "error_type": type(exc).__name__}
    if isinstance(exc, SafetyRefused):
        body["code"] = exc.code.value
        body["refused"] = [d.as_dict() for d in exc.decisions]
    if hint:
        body["hint"] = hint
    return json.dumps(body)


def _jsonable(v: Any) -> Any:
    try:
        import numpy as np

        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, np.generic):
            return v.item()
    except ImportError:  # pragma: no cover
        pass
    if hasattr(v, "as_dict"):
        return v.as_dict()
    if hasattr(v, "model_dump"):
        return v.model_dump(mode="json")
    return str(v)


TOOL_DEFS: dict[str, ToolDef] = {
    d.name: d
    for d in (
        ToolDef(
            "get_robot_state",
            "Read the robot's state: TCP position in the world frame [m] (x forward along the "
            "gantry rail, y left, z up), gantry position [m], the 7 joint values [m, rad], "
            "whether the run is paused or stopped, and the workspace envelope every motion must "
            "stay inside.",
        ),
        ToolDef(
            "move_relative",
            "Move the tool (TCP) by dx, dy, dz metres in the world frame, keeping its "
            "orientation: x is forward along the gantry rail (negative = backward), y is left, z "
            "is up. A single move is at most 0.5 m long and must end inside the workspace "
            "envelope; otherwise it is refused and nothing moves. Returns the TCP position "
            "before and after.",
            {
                "dx": ParamDef("number", "displacement along world x (forward) [m]"),
                "dy": ParamDef("number", "displacement along world y (left) [m]"),
                "dz": ParamDef("number", "displacement along world z (up) [m]"),
            },
            moves_robot=True,
            read_only=False,
        ),
        ToolDef(
            "get_plan",
            "The disassembly plan: its steps in order, each with its id, name, description, "
            "actor and how many of its parts are in each state (pending, removed, failed, "
            "needs_human, skipped).",
        ),
        ToolDef(
            "get_remaining_work",
            "What is left to do, from the plan's parts and their states (any step names): per "
            "step, 'robot' = fasteners the robot may remove now (ids for remove_parts), "
            "'waiting' = fasteners waiting for an earlier step, 'not_for_robot' = the "
            "operator's parts, with why. 'robot_part_ids': every robot part in plan order.",
            {"step": ParamDef("string", "a step id; omit for all steps", True)},
        ),
        ToolDef(
            "list_parts",
            "List the plan's parts as the cell's records hold them, filtered by step id (from "
            "get_plan), label (e.g. 'screw') and state ('pending', 'removed', 'failed', "
            "'needs_human', 'skipped', or 'remaining' = not removed and not skipped). Each part "
            "has its id, step, label, kind, state, attempts and position in the battery frame.",
            {
                "step": ParamDef("string", "a step id, e.g. 's02'; omit for all steps", True),
                "label": ParamDef("string", "a part label, e.g. 'screw'; omit for all", True),
                "state": ParamDef("string", "a state or 'remaining'; omit for all", True),
            },
        ),
        ToolDef(
            "remove_parts",
            "Remove the given parts with the robot (nut-runner, with vision and retries) and "
            "return each part's verified outcome: removed is true only when the sensors "
            "confirmed the removal, with the evidence; otherwise the state (failed, "
            "needs_human) and the reason. Give it get_remaining_work's 'robot' parts: if the "
            "safety policy refuses any part, nothing is attempted. Parts already removed are "
            "reported, not attempted again. This is the only way a part becomes removed.",
            {
                "part_ids": ParamDef(
                    "array",
                    "the ids of the parts to remove (from get_remaining_work)",
                    items="string",
                )
            },
            moves_robot=True,
            read_only=False,
            destructive=True,
        ),
        ToolDef(
            "scan",
            "Scan the pack (or a region of it) with the wrist camera: detect the parts, locate "
            "them in 3D and update their recorded positions. Returns how many detections were "
            "stored and which parts were registered or not seen.",
            {
                "region": ParamDef(
                    "array",
                    "[x_min, y_min, x_max, y_max] in the battery frame [m]; omit for the whole "
                    "pack",
                    True,
                    items="number",
                )
            },
            moves_robot=True,
            read_only=False,
        ),
        ToolDef(
            "request_human",
            "Ask the human operator at the cell to do something (e.g. remove a part the robot "
            "could not) and wait for their answer, which is returned. Does not change any "
            "part's recorded state.",
            {"instruction": ParamDef("string", "what the operator should do, in plain words")},
            read_only=False,
        ),
        ToolDef(
            "set_part_state",
            "Record a part as 'failed', 'needs_human', 'skipped' or back to 'pending', with a "
            "reason. A part cannot be recorded 'removed' here: only remove_parts records a "
            "removal, from the sensors' evidence.",
            {
                "part_id": ParamDef("string", "the part's id"),
                "state": ParamDef("string", "failed | needs_human | skipped | pending"),
                "reason": ParamDef("string", "why, in plain words"),
            },
            read_only=False,
        ),
    )
}


class CellTools:
    """The explicit tools over a cell (see the module doc).

    Args:
        worker: owns the `CellSession`.
        strategy: the removal strategy `remove_parts` uses (`rapid.skills.Strategy` value).
        actor: recorded as the actor of what the agent records in the store.
        on_call: called as `on_call(tool_name, arguments, result_text)` after each call (logs).
    """

    def __init__(
        self,
        worker: CellWorker,
        *,
        strategy: str = "servo_retry",
        actor: str = "agent",
        on_call: Callable[[str, dict[str, Any], str], None] | None = None,
    ) -> None:
        self.worker = worker
        self.strategy = strategy
        self.actor = actor
        self.on_call = on_call

    def call(self, name: str, arguments: dict[str, Any] | None = None) -> str:
        """Run tool `name` with `arguments`; returns its JSON text (errors as messages)."""
        args = dict(arguments or {})
        d = TOOL_DEFS.get(name)
        if d is None:
            out = error_message(
                ValidationError(f"no tool {name!r}; tools: {sorted(TOOL_DEFS)}", path="name")
            )
        else:
            unknown = sorted(set(args) - set(d.params))
            missing = sorted(k for k, p in d.params.items() if not p.nullable and k not in args)
            if unknown or missing:
                out = error_message(
                    ValidationError(
                        f"{name}: unknown argument(s) {unknown}, missing {missing}; it takes "
                        f"{sorted(d.params)}",
                        path=(unknown or missing)[0],
                    )
                )
            else:
                try:
                    out = getattr(self, f"_{name}")(**args)
                except (RapidError, ValueError, TypeError, KeyError) as exc:
                    out = error_message(exc)
        if self.on_call is not None:
            self.on_call(name, args, out)
        return out

    # ---- the tools ------------------------------------------------------------------------------
    def _get_robot_state(self) -> str:
        def fn(cell):
            env = cell.spec.workspace
            return cell.robot_state().as_dict() | {
                "workspace_envelope_m": {
                    "min": env.min.array().tolist(),
                    "max": env.max.array().tolist(),
                }
            }

        return ok(**self.worker.call(fn))

    def _move_relative(self, dx: Any, dy: Any, dz: Any) -> str:
        d = [bounds.number(v, k, unit="m") for k, v in (("dx", dx), ("dy", dy), ("dz", dz))]

        def fn(cell):
            before = cell.robot_state().tcp_xyz
            after = cell.move_relative(*d).tcp_xyz
            return before, after

        before, after = self.worker.call(fn)
        return ok(
            tcp_before_m=[round(v, 5) for v in before],
            tcp_after_m=[round(v, 5) for v in after],
            moved_m=[round(a - b, 5) for a, b in zip(after, before, strict=True)],
        )

    def _get_plan(self) -> str:
        def fn(cell):
            plan = cell.plan()
            counts = cell.step_counts()
            return {
                "plan_id": plan.id,
                "name": plan.name,
                "steps": [
                    {
                        "id": s.id,
                        "name": s.name,
                        "description": s.description,
                        "actor": s.actor,
                        "hazards": list(s.hazards),
                        "robot_may_act": cell.safety.decide_step(s.id).allowed,
                        "parts": len(s.part_ids),
                        "states": counts.get(s.id, {}),
                    }
                    for s in plan.steps
                ],
            }

        return ok(**self.worker.call(fn))

    def _get_remaining_work(self, step: Any = None) -> str:
        if step is not None:
            step = bounds.text(step, "step", max_chars=bounds.MAX_ID_CHARS)
        return ok(**self.worker.call(lambda cell: remaining_work(cell, step)))

    def _list_parts(
        self, step: str | None = None, label: str | None = None, state: str | None = None
    ) -> str:
        step = None if step is None else bounds.text(step, "step", max_chars=bounds.MAX_ID_CHARS)
        label = None if label is None else bounds.text(label, "label", max_chars=200)
        state = (
            None if state is None else bounds.text(state, "state", max_chars=bounds.MAX_ID_CHARS)
        )
        states: Any = state
        if isinstance(state, str) and state.lower() == "remaining":
            states = list(REMAINING_STATES)
        elif state is not None:
            from rapid.plan.models import PartState

            valid = [s.value for s in PartState]
            if state not in valid:
                raise ValidationError(
                    f"state {state!r} is not one of {valid + ['remaining']}", path="state"
                )
        parts = self.worker.call(lambda cell: cell.list_parts(step=step, label=label, state=states))
        return ok(count=len(parts), parts=[p.as_dict() for p in parts])

    def _remove_parts(self, part_ids: Any) -> str:
        part_ids = bounds.id_list(part_ids, "part_ids")
        strategy = self.strategy
        outcomes = self.worker.call(lambda cell: cell.remove_parts(list(part_ids), strategy))
        rows = [o.as_dict() for o in outcomes]
        n = sum(1 for o in outcomes if o.removed)
        return ok(
            removed=n,
            not_removed=len(outcomes) - n,
            outcomes=rows,
            note="removed=true only where the sensors confirmed the removal",
        )

    def _scan(self, region: Any = None) -> str:
        if region is not None:
            if not isinstance(region, list | tuple) or len(region) != 4:
                raise ValidationError(
                    "region must be [x_min, y_min, x_max, y_max] in the battery frame [m]",
                    path="region",
                )
            region = [bounds.number(v, f"region[{i}]", unit="m") for i, v in enumerate(region)]
        res = self.worker.call(lambda cell: cell.scan(region))
        return ok(**res.as_dict())

    def _request_human(self, instruction: Any) -> str:
        instruction = bounds.text(instruction, "instruction", max_chars=MAX_INSTRUCTION_CHARS)
        answer = self.worker.call(lambda cell: cell.request_human(instruction))
        return ok(answer=answer)

    def _set_part_state(self, part_id: Any, state: Any, reason: Any) -> str:
        part_id = bounds.text(part_id, "part_id", max_chars=bounds.MAX_ID_CHARS)
        reason = bounds.text(reason, "reason")
        actor = self.actor
        part = self.worker.call(
            lambda cell: cell.record_part_state(part_id, state, reason, actor=actor)
        )
        return ok(part_id=part.id, state=part.state)
