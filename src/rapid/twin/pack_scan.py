"""The scan of a pack on the digital twin: `rapid.perception.pipeline.scan_pack` with the twin's camera.

    report, world = twin_scan(spec, plan, seed=0)   # world.ground_truth() judges the report

A `World` from the plan (seeded placement and registration error), the `TwinCamera` with its sensor
model, and the world's joints set directly as the twin arm does. Frames: `world` in memory,
`battery` in the plan.
"""

from __future__ import annotations

from collections.abc import Callable

from rapid.cell.spec import CellSpec
from rapid.perception.detector import Detector
from rapid.perception.pipeline import ScanReport, ScanSettings, scan_pack
from rapid.plan.pack_cell import cell_for_plan
from rapid.plan.templates import template
from rapid.twin.camera import TwinCamera
from rapid.twin.world import World

__all__ = ["twin_scan"]


def twin_scan(
    spec: CellSpec | None = None,
    plan=None,
    *,
    seed: int = 0,
    world: World | None = None,
    detector: Detector | None = None,
    settings: ScanSettings | None = None,
    store=None,
    plan_id: str | None = None,
    run_id: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[ScanReport, World]:
    """`scan_pack` on the digital twin; returns (report, world) — the world holds the truth."""
    spec = spec or CellSpec.default()
    plan = plan if plan is not None else template("ioniq5", spec)
    spec = cell_for_plan(spec, plan)  # the pack's outline sizes the scan; the cell places it
    world = world if world is not None else World.from_plan(spec, plan, seed=seed)
    with TwinCamera(spec, world, seed=seed) as cam:
        report = scan_pack(spec, plan, cam, world.set_q, world.q, detector=detector, settings=settings,
                           store=store, plan_id=plan_id, run_id=run_id, progress=progress)  # fmt: skip
    return report, world
