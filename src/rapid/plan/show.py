"""A readable table of a plan: one row per step with its counts and states (`rapid plan show`)."""

from __future__ import annotations

import sys

from rich import box
from rich.console import Console
from rich.table import Table

from rapid.plan.models import Hazard, PartState, Plan

__all__ = ["plan_table", "state_summary", "console"]

_STATE_STYLE = {
    PartState.PENDING: "",
    PartState.ATTEMPTING: "yellow",
    PartState.REMOVED: "green",
    PartState.FAILED: "red",
    PartState.NEEDS_HUMAN: "magenta",
    PartState.SKIPPED: "dim",
}


def state_summary(counts: dict[PartState, int]) -> str:
    """`removed 2, pending 66` (rich markup), states in state-machine order, zeros left out."""
    parts = []
    for state in PartState:
        n = counts.get(state, 0)
        if n:
            style = _STATE_STYLE[state]
            text = f"{state.value} {n}"
            parts.append(f"[{style}]{text}[/]" if style else text)
    return ", ".join(parts) or "-"


def console() -> Console:
    """A console for plan tables: the terminal's width, or 120 columns when not a terminal."""
    return Console(width=None if sys.stdout.isatty() else 120)


_HAZARD_SHORT = {
    Hazard.HIGH_VOLTAGE: "HV",
    Hazard.HEAVY_LIFT: "lift",
    Hazard.SHARP_EDGES: "edges",
    Hazard.PINCH_POINT: "pinch",
    Hazard.CHEMICAL: "chem",
}


def plan_table(plan: Plan, title: str | None = None) -> Table:
    """One row per step: actor, hazards, parts (fasteners, with a pose, Table I count), states,
    manual time."""
    table = Table(
        title=title or f"{plan.name} ({plan.id}); poses in the {plan.frame} frame",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    table.add_column("step", no_wrap=True)
    table.add_column("name", min_width=18, max_width=26)
    table.add_column("actor", no_wrap=True)
    table.add_column("hazards", no_wrap=True)
    table.add_column("parts", justify="right", no_wrap=True)
    table.add_column("fasteners", justify="right")
    table.add_column("posed", justify="right")
    table.add_column("states", min_width=22)
    table.add_column("manual s", justify="right")
    for step in plan.steps:
        counts: dict[PartState, int] = {}
        for p in step.parts:
            counts[p.state] = counts.get(p.state, 0) + 1
        n = str(len(step.parts))
        if step.expected_count is not None and step.expected_count != len(step.parts):
            n += f" of {step.expected_count}"
        table.add_row(
            step.id,
            step.name,
            step.actor.value,
            ",".join(_HAZARD_SHORT[h] for h in step.hazards) or "-",
            n,
            str(sum(p.is_fastener for p in step.parts)),
            str(sum(p.registered for p in step.parts)),
            state_summary(counts),
            "-" if step.manual_time_s is None else f"{step.manual_time_s:.0f}",
        )
    total = {s: plan.count(s) for s in PartState}
    table.caption = (
        f"{len(plan.steps)} steps, {plan.count()} parts: {state_summary(total)}. "
        "posed: parts with a pose (the rest wait for a scan); "
        "'n of m': m in the manual teardown (Table I); HV: high voltage"
    )
    return table
