"""`rapid demo`: a short real sequence on the foundation (until the twin's demo replaces it).

Creates the Hyundai Ioniq 5 plan from its template, saves it as JSON, imports it into a fresh store
(`out/demo/rapid.sqlite` by default) and shows the stored plan: 12 steps; 8 and 68 fasteners in
steps 1 and 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "run_demo"]

DEFAULT_DEMO_DIR = "out/demo"


def register(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser(
        "demo", help="create the Ioniq 5 plan, store it in a fresh store, show it"
    )
    demo.add_argument(
        "--out", default=DEFAULT_DEMO_DIR, help=f"output folder (default: {DEFAULT_DEMO_DIR})"
    )
    demo.set_defaults(handler=lambda args: run_demo(Path(args.out)))


def _fresh(db: Path) -> None:
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)


def run_demo(out_dir: Path) -> int:
    from rapid.cell.spec import CellSpec
    from rapid.plan.io import save_plan
    from rapid.plan.models import PartKind
    from rapid.plan.show import console, plan_table
    from rapid.plan.templates import ioniq5
    from rapid.store.store import Store

    con = console()
    spec = CellSpec.default()
    plan = ioniq5(spec)
    plan_path = save_plan(plan, out_dir / "ioniq5.plan.json")
    con.print(f"1. plan from the template 'ioniq5' -> {plan_path}")

    db = out_dir / "rapid.sqlite"
    _fresh(db)
    with Store.open(db) as store:
        pid = store.import_plan(plan, source=str(plan_path), actor="demo")
        con.print(f"2. imported into a fresh store -> {db} (plan '{pid}')")
        stored = store.export_plan(pid)
        check = store.integrity_check()
        events = len(store.events(plan_id=pid))
    con.print(f"3. the plan as stored (integrity {check}, {events} event):")
    con.print(plan_table(stored))
    for step in stored.steps[:2]:
        kinds = {k: sum(p.kind == k for p in step.parts) for k in (PartKind.SCREW, PartKind.NUT)}
        con.print(
            f"step {step.id} ({step.description}): {sum(p.is_fastener for p in step.parts)} "
            f"fasteners ({kinds[PartKind.SCREW]} screws, {kinds[PartKind.NUT]} nuts)"
        )
    if stored != plan:  # the round trip must be exact
        con.print("[red]the stored plan differs from the template[/]")
        return 1
    return 0
