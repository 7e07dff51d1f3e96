"""Measuring a run: the demo's removal on the twin with every arm motion audited
(`rapid bench motion-audit`). A benchmark tool: it reads the twin's ground truth (the fasteners'
true poses) to place the parts in the collision model and to pick the study's task poses; the
robot's code (`rapid.motion.audit`, `rapid.motion.free_ik`) does not.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rapid.cell.mjcf import PartGeom
from rapid.cell.spec import CellSpec
from rapid.motion.audit import AuditingArm, AuditReport, audit_trajectories

__all__ = ["AuditSetting", "DEMO_SETTINGS", "audit_demo", "twin_fasteners", "twin_part_geoms"]


@dataclass(frozen=True)
class AuditSetting:
    """One way of checking the record: margin [m], cover on/off, parts as obstacles or not."""

    name: str
    margin_m: float
    cover: bool
    parts_collide: bool


DEMO_SETTINGS = (
    AuditSetting("margin 0, cover off, parts not obstacles", 0.0, False, False),
    AuditSetting("margin 5 mm, cover on, parts obstacles", 0.005, True, True),
)
"""The issue's measurement first (margin 0, cover off, parts not obstacles), then the spec's
margin with everything in place."""


def twin_part_geoms(world) -> list[PartGeom]:
    """The twin pack's present fasteners as collision primitives at their true poses: an upright
    cylinder from the surface up to the part's origin (its head's top)."""
    out = []
    for part in world.ground_truth().parts.values():
        h = float(part.appearance.height_m)
        if not (part.present and part.is_fastener and h > 0):
            continue
        top = part.T_world_part[:3, 3]
        out.append(PartGeom(part.part_id, tuple(float(v) for v in top - [0.0, 0.0, h]), 0.012, h))
    return out


def audit_demo(
    *,
    steps: Sequence[str] = ("s01", "s02"),
    max_parts: int | None = None,
    seed: int = 0,
    strategy: str = "servo_retry",
    spec: CellSpec | None = None,
    settings: Sequence[AuditSetting] = DEMO_SETTINGS,
    motion: str = "direct",
) -> tuple[dict[str, Any], dict[str, AuditReport]]:
    """Run the demo's removal on a fresh twin (Ioniq 5 template, pack `seed`) with every arm
    motion recorded by `AuditingArm`, then audit the record in each of `settings`; `motion`: the
    cell's motion mode ("planned" or "direct", `rapid.skills.cell`).

    Returns (the run's figures: removed, parts, motions, simulated minutes, wall seconds; the
    reports by setting name). The parts are checked at their poses before the run (a part
    removed during it stays an obstacle, which only ever adds counts near it)."""
    import tempfile
    from pathlib import Path

    from rapid.plan.templates import ioniq5
    from rapid.run.twin_cell import build_twin_cell
    from rapid.skills.executor import Executor
    from rapid.skills.operator import ScriptedOperator
    from rapid.skills.session import CellSession
    from rapid.store.store import Store

    spec = spec if spec is not None else CellSpec.default()
    wall0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="rapid-audit-") as tmp:
        store = Store.open(Path(tmp) / "audit.sqlite")
        store.import_plan(ioniq5(spec), actor="audit")
        pid = store.plan_ids()[0]
        cell = build_twin_cell(spec, store.export_plan(pid), seed=seed)
        cell.motion_mode = motion
        parts = twin_part_geoms(cell.extras["world"])
        arm = AuditingArm(cell.arm)
        cell.arm = arm
        operator = ScriptedOperator(default="done", name="audit operator")
        session = CellSession(spec, store, cell, operator=operator, plan_id=pid, owns_store=True)
        with session:
            ex = Executor(
                session, strategy=strategy, steps=list(steps), progress=False, max_parts=max_parts
            )
            run = ex.run()
            removed = len(store.parts(pid, state="removed"))
            total = sum(len(st.parts) for st in store.export_plan(pid).steps if st.id in steps)
        clock = cell.clock.snapshot()
        cover_shape = cell.cover_shape
    wall_run = time.perf_counter() - wall0
    reports = {
        s.name: audit_trajectories(
            spec,
            arm.motions,
            margin_m=s.margin_m,
            cover=(cover_shape or True) if s.cover else False,
            parts=parts,
            parts_collide=s.parts_collide,
        )
        for s in settings
    }
    figures = {
        "steps": list(steps),
        "seed": seed,
        "strategy": strategy,
        "motion": motion,
        "max_parts": max_parts,
        "status": str(run.status),
        "removed": removed,
        "parts": total,
        "motions_recorded": len(arm.motions),
        "simulated_min": clock["total_s"] / 60.0,
        "motion_min": clock.get("motion", 0.0) / 60.0,
        "run_wall_s": wall_run,
    }
    return figures, reports


def twin_fasteners(spec: CellSpec, plan, steps: Sequence[str], seed: int = 0):
    """`(part id, p_world)` of the twin pack's fasteners of `steps` (head tops, plan order)."""
    from rapid.twin.world import World

    truth = World.from_plan(spec, plan, seed=seed).ground_truth().parts
    out = []
    for step in plan.steps:
        if step.id not in steps:
            continue
        for part in step.parts:
            t = truth.get(part.id)
            if t is not None and t.is_fastener and t.present:
                out.append((part.id, t.p_world))
    return out
