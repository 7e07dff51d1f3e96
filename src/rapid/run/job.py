"""The main job: plan -> store -> cell -> scan, sequence, remove -> report, on any cell.

    rapid run [--cell cell.toml] [--plan plan.json] [--steps s01,s02] [--strategy servo_retry]
              [--resume | --fresh] [--dry-run] [--console [PORT]] [--seed N] [--out out/run]

Before anything is written, the job checks what it is given: the cell file, the plan (JSON path in
every error), the steps asked for, the strategy, and that every posed part of those steps lies
inside the workspace envelope; each problem is one line and the store is left as it was. Then the
plan is imported into the store (`--out/rapid.sqlite`) unless it holds it already (`--resume`),
the cell is built (`rapid.run.cells`: the twin by default, the hardware when `devices.mode =
"real"`), and the executor runs the steps. The report (`report.md`, `report.json`,
`cover_map.png`) covers every run of the plan in the store, not just the last one.

A device that fails during the run (a timeout, a dropped or malformed reply, a stall, an encoder
fault, a lost connection; docs/protocols/faults.md) stops every moving device
(`rapid.skills.device_guard`), the run is recorded `paused` with the fault, the job prints one
line `paused: <device> at <endpoint> failed during <call>: <why>. ...` and exits with
`EXIT_PAUSED`; `rapid run --resume` continues it once the cause is fixed.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import ConfigError, PlanError
from rapid.motion.modes import DEFAULT_MOTION
from rapid.plan.models import Plan
from rapid.plan.pack_cell import cell_for_plan

__all__ = [
    "JobOptions",
    "demo_options",
    "run_job",
    "load_job_plan",
    "check_plan_for_cell",
    "EXIT_PAUSED",
]

EXIT_PAUSED = 3
"""The job's exit code when a device fault paused it (continue with `--resume`)."""

STRATEGIES = ("taught", "vision", "servo", "servo_retry")
DEMO_STEPS = ("s01", "s02")


@dataclass(frozen=True)
class JobOptions:
    """What `rapid run` was asked for.

    out_dir: where the store and the report go; cell_path: `cell.toml` (None: the research cell);
    plan_path: a plan JSON (None: the store's plan when resuming, else the Ioniq 5 template);
    steps: step ids (None: every step of the plan); seed: the twin pack's seed; resume: continue
    the store in `out_dir`; fresh: start over, deleting the store in `out_dir`; dry_run: plan the
    whole job and move nothing; console_port: serve the operator's console (review: each robot
    step waits for the operator's approval there, `rapid.skills.review`); bridge_port: serve the
    job's topics and run control over rosbridge (`rapid.bridge`); record: write the run's MCAP log
    (`rapid.logs`: joint states, current, frames, events) beside the store; interactive: ask the
    operator on the terminal; max_parts: at most N parts per step; motion: the cell's motion mode
    ("direct" or "planned", `rapid.skills.cell`); audit: on the twin, check every executed motion
    in the collision model for the report's `collisions` (None: with planned motion); on_cell:
    called with the built cell before the run starts (a fault campaign arms its injector there;
    not a flag).
    """

    out_dir: Path = Path("out/run")
    cell_path: Path | None = None
    plan_path: Path | None = None
    steps: tuple[str, ...] | None = None
    strategy: str = "servo_retry"
    seed: int = 0
    resume: bool = False
    fresh: bool = False
    dry_run: bool = False
    console_port: int | None = None
    review: bool = False
    bridge_port: int | None = None
    record: bool = True
    interactive: bool = False
    max_parts: int | None = None
    progress: bool = True
    title: str = "run"
    motion: str = DEFAULT_MOTION
    audit: bool | None = None
    on_cell: Callable[[Any], None] | None = None


def demo_options(out_dir: Path = Path("out/demo"), **kwargs) -> JobOptions:
    """`rapid demo`: the Ioniq 5 template's steps 1-2 on a fresh twin (or `resume=True`)."""
    opts = JobOptions(out_dir=out_dir, steps=DEMO_STEPS, title="demo", **kwargs)
    return replace(opts, fresh=not opts.resume)


# ---- checks before anything is written ------------------------------------------------------------
def load_job_plan(opts: JobOptions, spec: CellSpec) -> Plan | None:
    """The plan file, the template, or None (resuming a store: its own plan)."""
    if opts.plan_path is not None:
        from rapid.plan.io import load_plan

        return load_plan(opts.plan_path)
    if opts.resume:
        return None
    from rapid.plan.templates import ioniq5

    return ioniq5(spec)


def check_plan_for_cell(plan: Plan, spec: CellSpec, steps: tuple[str, ...] | None) -> list[str]:
    """The steps to run, after checking them and their parts against the cell.

    Raises `ConfigError` for unknown steps and `PlanError` listing every posed part of those steps
    whose position falls outside the workspace envelope (one line each)."""
    ids = [st.id for st in plan.steps]
    if steps is None:
        chosen = ids
    else:
        unknown = [s for s in steps if s not in ids]
        if unknown:
            raise ConfigError(
                f"--steps: {', '.join(unknown)} not in plan {plan.id!r} (its steps: {', '.join(ids)})"
            )
        chosen = [s for s in ids if s in steps]
    T_wb = spec.T_world_battery()
    problems = []
    for st in plan.steps:
        if st.id not in chosen:
            continue
        for part in st.parts:
            if part.pose is None:
                continue
            p_world = (T_wb @ part.pose.matrix())[:3, 3]
            why = spec.workspace.violation(p_world)
            if why is not None:
                problems.append(
                    f"part {part.id} (step {st.id}) at {np.round(p_world, 3).tolist()} m: {why}"
                )
    if problems:
        shown = problems[:20]
        more = f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else ""
        raise PlanError(
            f"{len(problems)} part(s) of plan {plan.id!r} lie outside the cell's workspace envelope "
            "(check the battery placement in cell.toml or the plan's poses):\n  "
            + "\n  ".join(shown)
            + more
        )
    return chosen


def _fresh(db: Path) -> None:
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)


def _stored_plan_id(db: Path) -> str | None:
    """The plan held by the store at `db` (None: no store there, or an empty one)."""
    if not db.exists():
        return None
    from rapid.store.store import Store

    with contextlib.closing(Store.open(db, readonly=True)) as store:
        ids = store.plan_ids()
    return ids[0] if ids else None


# ---- the job -----------------------------------------------------------------------------------
def run_job(opts: JobOptions) -> int:
    """Run (or with `dry_run`, plan) the main job; returns the exit code (0: all done)."""
    from rich.console import Console

    con = Console()
    wall0 = time.perf_counter()
    if opts.strategy not in STRATEGIES:
        raise ConfigError(f"--strategy {opts.strategy!r}: choose one of {', '.join(STRATEGIES)}")
    if opts.motion not in ("direct", "planned"):
        raise ConfigError(f"--motion {opts.motion!r}: choose direct or planned")
    if opts.resume and opts.fresh and opts.title != "demo":
        raise ConfigError("--resume and --fresh are alternatives")
    if opts.console_port is not None and opts.interactive:
        raise ConfigError(
            "--console and --interactive are alternatives: the operator is asked in the console "
            "or on the terminal"
        )
    spec = CellSpec.load(str(opts.cell_path)) if opts.cell_path is not None else CellSpec.default()
    db = opts.out_dir / "rapid.sqlite"
    stored = _stored_plan_id(db)
    plan = load_job_plan(opts, spec)
    if opts.resume:
        if stored is None:
            raise ConfigError(f"--resume: no plan in {db} to continue (run without --resume)")
        if plan is not None and plan.id != stored:
            raise ConfigError(
                f"--resume: {db} holds plan {stored!r}, not {plan.id!r} from {opts.plan_path}"
            )
    elif stored is not None and not opts.fresh and not opts.dry_run:
        raise ConfigError(
            f"{db} already holds plan {stored!r}: pass --resume to continue it, --fresh to start "
            "over (deletes that store), or another --out"
        )
    if plan is not None:
        check_plan_for_cell(plan, spec, opts.steps)  # before anything is written
    if opts.dry_run:
        return _dry_run(con, spec, opts, plan, db, stored)

    from rapid.store.store import Store

    opts.out_dir.mkdir(parents=True, exist_ok=True)
    if opts.fresh and not opts.resume:
        _fresh(db)
    store = Store.open(db)
    try:
        if not store.plan_ids():
            assert plan is not None
            source = f"file {opts.plan_path}" if opts.plan_path else "template ioniq5"
            store.import_plan(plan, source=source, actor=opts.title)
            where = "fresh twin pack" if spec.devices.mode == "sim" else "real cell"
            con.print(f"1. {where} (seed {opts.seed}); plan {plan.id!r} imported into {db}")
        else:
            con.print(f"1. resuming the job in {db} (twin pack seed {opts.seed})")
        pid = store.plan_ids()[0]
        plan_now = store.export_plan(pid)
        steps = check_plan_for_cell(plan_now, spec, opts.steps)
        removed = [p.id for p in store.parts(pid, state="removed")]
        return _execute(con, spec, opts, store, pid, steps, removed, db, wall0)
    except BaseException:
        store.close()
        raise


def _operator(opts: JobOptions, spec: CellSpec):
    from rapid.skills.operator import CliOperator, ScriptedOperator

    if opts.console_port is not None:
        from rapid.hmi import WebOperator

        return WebOperator()
    if opts.interactive or spec.devices.mode == "real":
        return CliOperator()  # a real cell is never answered by a script
    return ScriptedOperator(default="done", name=f"{opts.title} operator")


def _execute(con, spec, opts, store, pid, steps, removed, db, wall0) -> int:
    from rapid.run.cells import build_cell
    from rapid.run.report import audit_motions, write_report
    from rapid.skills.device_guard import DeviceGuard
    from rapid.skills.executor import Executor
    from rapid.skills.session import CellSession

    plan = store.export_plan(pid)
    spec = cell_for_plan(spec, plan)  # the pack's outline (scan views, cover map); cell placement
    cell = build_cell(spec, plan, seed=opts.seed, removed=removed)
    cell.motion_mode = opts.motion
    audit = opts.motion == "planned" if opts.audit is None else opts.audit
    if audit:
        audit_motions(cell)  # on the twin: every executed motion checked for the report
    guard = DeviceGuard.install(cell)  # a device fault pauses the run (docs/protocols/faults.md)
    if opts.on_cell is not None:
        opts.on_cell(cell)
    recorder = None
    if opts.record:
        import importlib.util

        if importlib.util.find_spec("mcap") is None:
            con.print("   note: no MCAP log (install the `logs` extra: pip install 'rapid[logs]')")
        else:
            from rapid.logs import RunRecorder

            recorder = RunRecorder.attach(cell)
    operator = _operator(opts, spec)
    session = CellSession(spec, store, cell, operator=operator, plan_id=pid, owns_store=True)
    console = review = None
    if opts.console_port is not None:
        from rapid.hmi import ConsoleServer
        from rapid.hmi.live import LiveFeed
        from rapid.skills.review import StepReview

        operator.control = session.control  # a stop releases a waiting request
        if opts.review:
            review = StepReview(store, pid, spec=spec, control=session.control)
        try:
            console = ConsoleServer(
                db,
                plan_id=pid,
                operator=operator,
                control=session.control,
                safety=session.safety,
                review=review,
                live=None if recorder is None else LiveFeed(recorder),
                spec=spec,
                report_dir=opts.out_dir,
                port=opts.console_port,
            ).start()
        except (OSError, OverflowError) as exc:
            session.close()
            raise ConfigError(
                f"cannot serve the console on port {opts.console_port}: {exc}"
            ) from None
        con.print(f"   operator console: {console.url} (requests wait for an answer there)")
    with session, contextlib.ExitStack() as stack:
        guard.stopped = lambda: session.control.stopped  # an operator's stop is no fault
        if console is not None:
            stack.callback(console.close)
        if opts.bridge_port is not None:
            bridge = _serve_bridge(session, db, opts.bridge_port)
            stack.callback(bridge.close)
            con.print(f"   bridge: {bridge.url} (rosbridge v2: topics, pause / resume / stop)")
        ex = Executor(
            session,
            strategy=opts.strategy,
            steps=list(steps),
            progress=opts.progress,
            max_parts=opts.max_parts,
            review=review,
        )
        con.print(f"2. scan, register and remove steps {', '.join(steps)} with {opts.strategy}")
        run_report = ex.run()
        if recorder is not None:
            from rapid.logs import recording_path

            mcap = recorder.write_mcap(
                recording_path(db, run_report.run_id), store=store, run_id=run_report.run_id
            )
            con.print(f"   log: {mcap} (MCAP; `rapid log export` merges later events)")
        job = write_report(
            opts.out_dir,
            spec=spec,
            store=store,
            plan_id=pid,
            steps=list(steps),
            seed=opts.seed,
            title=opts.title,
            run_report=run_report,
            clock_breakdown=dict(cell.clock.breakdown),
            wall_time_s=time.perf_counter() - wall0,
            cell=cell,
        )
    con.print("\n".join(job.lines[2:]))
    from rapid.plan.show import console as plan_console
    from rapid.plan.show import plan_table

    plan_console().print(plan_table(job.plan, title="the plan as stored after the run"))
    con.print(
        f"3. report: {opts.out_dir / 'report.md'}, {opts.out_dir / 'report.json'}; wall "
        f"{time.perf_counter() - wall0:.0f} s"
    )
    if run_report.status == "paused" and run_report.fault is not None:
        con.print(
            f"paused: {run_report.fault['message']}. Fix the cause, then continue with: rapid "
            f"{'demo' if opts.title == 'demo' else 'run'} --resume --out {opts.out_dir}",
            markup=False,
            highlight=False,
            soft_wrap=True,  # one line, whatever the terminal's width (grep finds it whole)
        )
        return EXIT_PAUSED
    # with --max-parts the rest of the steps is left on purpose
    finished = run_report.status == "completed" and (opts.max_parts is not None or not job.left)
    return 0 if finished else 1


def _serve_bridge(session, db: Path, port: int):
    from rapid.bridge import BridgeServer, RunControlServices
    from rapid.bridge.feed import SessionFeed

    feed = SessionFeed(session, db, camera=False)
    try:
        return BridgeServer(RunControlServices(session.control), feed, port=port).start()
    except OSError as exc:
        raise ConfigError(f"cannot serve the bridge on port {port}: {exc}") from None


def _dry_run(con, spec, opts, plan, db, stored) -> int:
    """Connect, read the devices, plan every motion, move nothing, write nothing."""
    from rapid.run.cells import build_cell
    from rapid.run.dry_run import plan_job, print_plan

    removed: list[str] = []
    if plan is None or (opts.resume and stored is not None):
        from rapid.store.store import Store

        with contextlib.closing(Store.open(db, readonly=True)) as store:
            pid = store.plan_ids()[0]
            plan = store.export_plan(pid)
            removed = [p.id for p in store.parts(pid, state="removed")]
    steps = check_plan_for_cell(plan, spec, opts.steps)
    spec = cell_for_plan(spec, plan)  # the pack's outline (scan views, collision box)
    cell = build_cell(spec, plan, seed=opts.seed, removed=removed)
    try:
        job = plan_job(spec, plan, cell, steps=steps, strategy=opts.strategy, skip=set(removed))
    finally:
        cell.close()
    print_plan(con, job)
    return 0 if not job.refused else 1
