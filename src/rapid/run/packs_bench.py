"""`rapid bench packs`: the main job (`rapid run --plan P`) on several pack models, judged by the
twin's truth.

Each trial is `run_job` exactly as `rapid run --plan P --steps ... --seed S` runs it (a fresh store
in its own folder, the twin cell from the cell builders), with two observers added from outside:
the twin cell's `World` is kept when the cell builder makes it, and every joint state the twin
arm and gantry set on it is recorded. After the job: the robot-step fasteners, how many the store
records removed by the robot, how many the twin's truth has removed, false successes (recorded
removed, still on the pack), the executed TCP samples outside the workspace envelope (the spec's
forward kinematics at every recorded joint state), and the job's simulated cell time from its
report. This module reads the twin's ground truth: it is a benchmark, not robot code.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapid.errors import RapidError

__all__ = ["PackTrial", "pack_trial", "run_packs_bench"]


@dataclass(frozen=True)
class PackTrial:
    """One job: the plan file, the twin pack's seed, the steps (None: the plan's robot steps with
    posed fasteners), the strategy, and at most `max_parts` parts per step (None: all)."""

    plan_path: str
    seed: int = 0
    steps: tuple[str, ...] | None = None
    strategy: str = "servo_retry"
    max_parts: int | None = None


@contextlib.contextmanager
def _observed_twin(seen: dict):
    """Keep the world of the twin cell the job builds, and record its joint states."""
    import rapid.run.cells as cells

    original = cells.build_twin_cell

    def build(spec, plan, **kwargs):
        cell = original(spec, plan, **kwargs)
        world = cell.extras["world"]
        qs: list[np.ndarray] = []
        set_q = world.set_q

        def recording_set_q(q) -> None:
            set_q(q)
            qs.append(np.array(q, dtype=float))

        world.set_q = recording_set_q  # the arm, the gantry and the servo all move through it
        seen.update(world=world, qs=qs, spec=spec)
        return cell

    cells.build_twin_cell = build
    try:
        yield
    finally:
        cells.build_twin_cell = original


def _robot_steps(plan) -> tuple[str, ...]:
    return tuple(
        st.id
        for st in plan.steps
        if st.actor.value == "robot" and any(p.is_fastener and p.pose is not None for p in st.parts)
    )


def pack_trial(trial: PackTrial, out_dir: Path | None = None) -> dict:
    """Run one job and judge it (see the module docstring)."""
    from rapid.kinematics.fk import fk_tcp
    from rapid.plan.io import load_plan
    from rapid.run.job import JobOptions, run_job
    from rapid.twin.world import PartState

    plan = load_plan(trial.plan_path)
    steps = trial.steps or _robot_steps(plan)
    seen: dict = {}
    with contextlib.ExitStack() as stack:
        if out_dir is None:
            out_dir = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "run"
        t0 = time.perf_counter()
        with _observed_twin(seen):
            code = run_job(
                JobOptions(
                    out_dir=out_dir,
                    plan_path=Path(trial.plan_path),
                    steps=steps,
                    strategy=trial.strategy,
                    seed=trial.seed,
                    fresh=True,
                    record=False,
                    progress=False,
                    max_parts=trial.max_parts,
                )
            )
        wall = time.perf_counter() - t0
        report = json.loads((out_dir / "report.json").read_text())
    world, spec = seen["world"], seen["spec"]
    truth = world.ground_truth().parts
    ids = [
        pid
        for st in plan.steps
        if st.id in steps
        for pid in [p.id for p in st.parts if p.is_fastener][: trial.max_parts]
    ]
    robot = {pid for d in report["steps"] for pid in d["removed_by_robot"]}
    operator = {pid for d in report["steps"] for pid in d["removed_by_operator"]}
    qs = np.array(seen["qs"]) if seen["qs"] else np.zeros((0, 7))
    outside = 0
    for q in qs:
        if spec.workspace.violation(fk_tcp(spec, q)[:3, 3]) is not None:
            outside += 1
    return {
        "plan": plan.id,
        "pack": plan.pack.id if plan.pack is not None else plan.battery_model,
        "seed": trial.seed,
        "steps": list(steps),
        "exit_code": code,
        "fasteners": len(ids),
        "removed_by_robot": len(robot),
        "removed_by_operator": len(operator),
        "truth_removed": sum(1 for i in ids if truth[i].state == PartState.REMOVED),
        "false_successes": sum(1 for i in robot if truth[i].present),
        "tcp_samples": int(len(qs)),
        "tcp_outside_envelope": outside,
        "cover_min": report["sim_cell_time_min"],
        "wall_s": round(wall, 1),
        "left": report["not_removed"],
    }


def run_packs_bench(
    plan_paths: list[str],
    seeds: list[int],
    *,
    steps: tuple[str, ...] | None = None,
    strategy: str = "servo_retry",
    max_parts: int | None = None,
    json_path: str | None = None,
    progress=None,
) -> list[dict]:
    """Every plan at every seed, in order; rows as `pack_trial` returns them."""
    rows = []
    for path in plan_paths:
        for seed in seeds:
            try:
                row = pack_trial(PackTrial(path, seed, steps, strategy, max_parts))
            except RapidError as exc:  # the job refused: a row that says why, and go on
                row = {"plan": path, "pack": Path(path).stem, "seed": seed, "error": str(exc)}
            rows.append(row)
            if progress:
                progress(row)
            if json_path:
                Path(json_path).write_text(json.dumps(rows, indent=2))
    return rows
