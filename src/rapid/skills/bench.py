"""`rapid bench removal`: single-shot success and cover time per strategy on the twin.

For each strategy and trial a fresh twin pack (seed `seed + trial`) and a fresh store: taught-in
poses are taught first (not timed), vision-based strategies scan the cover (timed); then the 68
cover fasteners of step s02 are removed in TSP order. Time is the cell's simulated time (planned
trajectory durations, force-mode approach, unscrewing, camera frames), never wall clock.
Success = removed by the robot with evidence. `false_attempts` = attempts at fasteners that are not
on the pack (ground truth, read by the benchmark only); `duplicates` = attempts at a part after its
confirmed removal. Rows: `{"strategy", "trials", "success_rate", "cover_min", "false_attempts"}`.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

__all__ = ["run_bench", "BENCH_STRATEGIES"]

BENCH_STRATEGIES = ("taught", "taught_2.5in", "vision", "servo", "servo_retry")


def _one(strategy: str, seed: int, step: str, max_parts: int | None) -> dict:
    from rapid.cell.spec import CellSpec
    from rapid.plan.templates import ioniq5
    from rapid.skills.operator import ScriptedOperator
    from rapid.skills.results import Strategy
    from rapid.skills.session import CellSession
    from rapid.skills.teach import teach_twin
    from rapid.skills.twin_cell import build_twin_cell
    from rapid.store.store import Store
    from rapid.twin.world import PartState

    spec = CellSpec.default()
    if strategy == "taught_2.5in":
        spec = spec.model_copy(update={"tool": spec.tool.model_copy(update={"extension": "2.5in"})})
    strat = Strategy("taught" if strategy.startswith("taught") else strategy)
    with tempfile.TemporaryDirectory() as d:
        store = Store.open(Path(d) / "bench.sqlite", synchronous="NORMAL")
        store.import_plan(ioniq5(spec), actor="bench")
        pid = store.plan_ids()[0]
        cell = build_twin_cell(spec, store.export_plan(pid), seed=seed,
                               with_camera=True)  # fmt: skip
        world = cell.extras["world"]
        absent = {k for k, p in world.ground_truth().parts.items() if p.state == PartState.MISSING}
        s = CellSession(spec, store, cell, operator=ScriptedOperator(), plan_id=pid,
                        owns_store=True)  # fmt: skip
        with s:
            ids = [p.id for p in s.list_parts(step=step) if p.kind in ("screw", "nut", "bolt")]
            ids = ids[:max_parts] if max_parts else ids
            if strat == Strategy.TAUGHT:
                teach_twin(s, ids, seed=seed)
            t0 = cell.clock.now()
            if strat != Strategy.TAUGHT:
                s.scan(step=step)
            s.run_id = store.start_run(pid, actor="bench")
            outs = s.remove_parts(ids, strat)
            sim = cell.clock.now() - t0
            ev = store.events(plan_id=pid)
            starts = [e.part_id for e in ev if e.kind == "part.attempt_started"]
            removed_at = {e.part_id: e.seq for e in ev if e.kind == "part.removed"}
            dup = sum(1 for e in ev if e.kind == "part.attempt_started"
                      and e.part_id in removed_at and e.seq > removed_at[e.part_id])  # fmt: skip
            gt = world.ground_truth().parts
            truth_gone = sum(1 for i in ids if gt[i].state == PartState.REMOVED)
            false_success = sum(1 for o in outs if o.removed and gt[o.part_id].present)
            failures = {o.part_id: [a.signature.value for a in o.attempts] for o in outs
                        if not o.removed}  # fmt: skip
            return {
                "n": len(ids),
                "removed": sum(o.removed for o in outs),
                "first_try": sum(o.removed and o.n_attempts == 1 for o in outs),
                "attempts": len(starts),
                "false_attempts": sum(1 for p in starts if p in absent),
                "duplicates": dup,
                "truth_removed": truth_gone,
                "false_success": false_success,
                "failures": failures,
                "sim_s": sim,
            }


def _count(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out


def run_bench(strategies: list[str], trials: int, seed: int, *, step: str = "s02",
              max_parts: int | None = None, json_path: str | None = None) -> list[dict]:  # fmt: skip
    from rich.console import Console
    from rich.table import Table

    con = Console()
    con.print(f"rapid bench removal: strategies {','.join(strategies)}, trials {trials}, "
              f"seed {seed}, step {step}; simulated cell time")  # fmt: skip
    rows = []
    for strat in strategies:
        res = []
        for k in range(trials):
            w0 = time.perf_counter()
            r = _one(strat, seed + k, step, max_parts)
            res.append(r)
            con.print(f"  {strat} trial {k}: {r['removed']}/{r['n']} removed "
                      f"({r['first_try']} first try), {r['sim_s'] / 60:.1f} min simulated, "
                      f"wall {time.perf_counter() - w0:.0f} s; not removed: {r['failures']}")  # fmt: skip
        n = sum(r["n"] for r in res)
        rows.append({
            "strategy": strat,
            "trials": n,
            "success_rate": round(sum(r["removed"] for r in res) / n, 4),
            "first_try_rate": round(sum(r["first_try"] for r in res) / n, 4),
            "cover_min": round(statistics.mean(r["sim_s"] for r in res) / 60, 2),
            "cover_min_median": round(statistics.median(r["sim_s"] for r in res) / 60, 2),
            "false_attempts": sum(r["false_attempts"] for r in res),
            "duplicates": sum(r["duplicates"] for r in res),
            "attempts": sum(r["attempts"] for r in res),
            "truth_agrees": all(r["truth_removed"] == r["removed"] for r in res),
            "false_success": sum(r["false_success"] for r in res),
            "failure_signatures": _count(sig for r in res for f in r["failures"].values()
                                         for sig in f[-1:]),
        })  # fmt: skip
    t = Table(title=f"fastener removal, step {step} (seed {seed})")
    for c in ("strategy", "trials", "success %", "first try %", "cover min", "attempts",
              "false att.", "dupl.", "truth agrees"):  # fmt: skip
        t.add_column(c)
    for r in rows:
        t.add_row(r["strategy"], str(r["trials"]), f"{100 * r['success_rate']:.2f}",
                  f"{100 * r['first_try_rate']:.2f}", f"{r['cover_min']:.2f}", str(r["attempts"]),
                  str(r["false_attempts"]), str(r["duplicates"]), str(r["truth_agrees"]))  # fmt: skip
    con.print(t)
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=2))
    return rows
