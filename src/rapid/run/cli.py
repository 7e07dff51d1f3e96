"""`rapid run` (the main job on any cell and plan) and `rapid demo` (the same on the Ioniq 5 twin)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rapid.errors import ConfigError
from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES

__all__ = ["register", "register_bench"]

DEFAULT_RUN_DIR = "out/run"
DEFAULT_DEMO_DIR = "out/demo"
STRATEGIES = ["taught", "vision", "servo", "servo_retry"]
MAX_SEED = 2**32 - 1
"""The twin pack's seed is a 32-bit unsigned integer (the random generators' seed words)."""


def _common(p: argparse.ArgumentParser, out_default: str) -> None:
    p.add_argument(
        "--out", default=out_default, help=f"store and report folder (default: {out_default})"
    )
    p.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    p.add_argument("--resume", action="store_true", help="continue the job in --out's store")
    p.add_argument("--strategy", default="servo_retry", choices=STRATEGIES)
    p.add_argument("--max-parts", type=int, default=None, help="at most N parts per step")
    p.add_argument("--interactive", action="store_true", help="ask the operator on the terminal")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-record", action="store_true", help="do not write the run's MCAP log beside the store"
    )
    p.add_argument(
        "--bridge",
        nargs="?",
        type=int,
        const=9090,
        default=None,
        metavar="PORT",
        help="serve the job's topics (/joint_states, /tf, the nut-runner, events) and its run "
        "control over rosbridge v2 on ws://127.0.0.1:PORT (default 9090; 0: any free port)",
    )
    p.add_argument(
        "--console",
        nargs="?",
        type=int,
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the operator's web console on 127.0.0.1:PORT (default 8765) during the run: "
        "operator requests are answered there, and the run can be paused, resumed or stopped",
    )
    p.add_argument(
        "--motion",
        choices=MOTION_MODES,
        default=DEFAULT_MOTION,
        help="planned, collision-checked motion in gantry-only and arm-only phases (default) or "
        "direct, unchecked joint moves (twin only; docs/motion.md)",
    )
    p.add_argument(
        "--audit",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="on the twin, check every executed motion in the collision model and report the "
        "collisions (default: with --motion planned)",
    )
    p.add_argument(
        "--review",
        action="store_true",
        help="with --console: each robot step waits after its scan until the operator approves "
        "it in the console (reject a false detection, add a missed fastener first)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser(
        "run",
        help="the main job on the cell cell.toml describes (the twin by default) and any plan",
        description="Scan, sequence and remove the plan's parts on the cell. Without --plan: the "
        "Ioniq 5 template (or, with --resume, the store's plan). Checks everything before it "
        "writes: a bad cell file, plan, step or strategy is an error and changes nothing.",
    )
    run.add_argument(
        "--cell", type=Path, default=None, help="cell.toml (default: the research cell)"
    )
    run.add_argument(
        "--plan", type=Path, default=None, help="plan JSON (default: Ioniq 5 template)"
    )
    run.add_argument("--steps", default=None, help="comma-separated step ids (default: all)")
    run.add_argument("--fresh", action="store_true", help="start over: delete --out's store first")
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, read the devices, plan every motion and print the job with its times; "
        "moves nothing and writes nothing",
    )
    _common(run, DEFAULT_RUN_DIR)
    run.set_defaults(handler=_run)

    demo = sub.add_parser(
        "demo",
        help="rapid run with the Ioniq 5 template on a fresh twin: the top cover (steps 1-2)",
    )
    demo.add_argument("--steps", default="s01,s02", help="steps to run (default s01,s02)")
    _common(demo, DEFAULT_DEMO_DIR)
    demo.set_defaults(handler=_demo)


def _steps(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    steps = tuple(s.strip() for s in text.split(",") if s.strip())
    if not steps:
        raise ConfigError("--steps: give at least one step id, e.g. --steps s01,s02")
    return steps


def _check_console(args) -> None:
    for name in ("console", "bridge"):
        port = getattr(args, name)
        if port is not None and not 0 <= port <= 65535:
            raise ConfigError(f"--{name} PORT must be in [0, 65535], got {port}")
    if args.review and args.console is None:
        raise ConfigError("--review needs --console: the operator approves each step there")
    if args.max_parts is not None and args.max_parts < 1:
        raise ConfigError(f"--max-parts must be at least 1, got {args.max_parts}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ConfigError(f"--seed must be in [0, {MAX_SEED}], got {args.seed}")


def _run(args) -> int:
    from rapid.run.job import JobOptions, run_job

    _check_console(args)
    return run_job(
        JobOptions(
            out_dir=Path(args.out),
            cell_path=args.cell,
            plan_path=args.plan,
            steps=_steps(args.steps),
            strategy=args.strategy,
            seed=args.seed,
            resume=args.resume,
            fresh=args.fresh,
            dry_run=args.dry_run,
            console_port=args.console,
            review=args.review,
            bridge_port=args.bridge,
            record=not args.no_record,
            interactive=args.interactive,
            max_parts=args.max_parts,
            progress=not args.no_progress,
            motion=args.motion,
            audit=args.audit,
        )
    )


def _demo(args) -> int:
    from rapid.run.job import demo_options, run_job

    _check_console(args)
    opts = demo_options(
        Path(args.out),
        seed=args.seed,
        resume=args.resume,
        strategy=args.strategy,
        console_port=args.console,
        review=args.review,
        bridge_port=args.bridge,
        record=not args.no_record,
        interactive=args.interactive,
        max_parts=args.max_parts,
        progress=not args.no_progress,
        motion=args.motion,
        audit=args.audit,
    )
    from dataclasses import replace

    return run_job(replace(opts, steps=_steps(args.steps)))


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    _register_fault_bench(bench_sub)
    a = bench_sub.add_parser(
        "motion-audit",
        help="the demo's removal on the twin, every motion the arm executed checked for collisions",
        description=(
            "Runs the removal of --steps on a fresh twin pack with the arm wrapped in AuditingArm, "
            "then checks every executed motion, resampled at <= 5 mm of robot motion, in the "
            "cell's collision model: margin 0 with the cover off and parts not obstacles, and "
            "the spec's 5 mm margin with cover and parts in place. With --candidates, also the "
            "collision-free IK choice per fastener (candidates, free ones, free approach, time)."
        ),
    )
    a.add_argument("--steps", default="s01,s02", help="comma-separated step ids (default s01,s02)")
    a.add_argument("--max-parts", type=int, default=None, help="at most N parts per step")
    a.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    a.add_argument(
        "--strategy",
        default="servo_retry",
        choices=("taught", "vision", "servo", "servo_retry"),
        help="removal strategy (default servo_retry)",
    )
    a.add_argument(
        "--motion",
        choices=MOTION_MODES,
        default="direct",
        help="the cell's motion (default direct, the unchecked joint moves the audit first "
        "measured; planned: every motion planned and checked)",
    )
    a.add_argument(
        "--candidates",
        action="store_true",
        help="also measure the collision-free IK choice for every fastener of --steps",
    )
    a.add_argument("--json", metavar="PATH", help="write the figures and reports as JSON")
    a.set_defaults(handler=_bench_motion_audit)


def _bench_motion_audit(args: argparse.Namespace) -> int:
    import json
    import statistics
    from pathlib import Path

    from rich.console import Console

    from rapid.cell.spec import CellSpec
    from rapid.errors import ValidationError
    from rapid.run.audit_bench import audit_demo

    steps = tuple(s.strip() for s in args.steps.split(",") if s.strip())
    if not steps:
        raise ValidationError("needs at least one step id", path="--steps")
    if args.max_parts is not None and args.max_parts < 1:
        raise ValidationError(f"must be >= 1, got {args.max_parts}", path="--max-parts")
    console = Console()
    spec = CellSpec.default()
    figures, reports = audit_demo(
        steps=steps,
        max_parts=args.max_parts,
        seed=args.seed,
        strategy=args.strategy,
        spec=spec,
        motion=args.motion,
    )
    console.print(
        f"motion-audit: steps {','.join(steps)}, seed {args.seed}, {args.strategy}, "
        f"{args.motion} motion: removed "
        f"{figures['removed']} of {figures['parts']} parts, {figures['motions_recorded']} motions "
        f"recorded, {figures['simulated_min']:.2f} min simulated (motion "
        f"{figures['motion_min']:.2f}), run {figures['run_wall_s']:.0f} s wall"
    )
    out = {"figures": figures, "reports": {k: r.as_json() for k, r in reports.items()}}
    for name, report in reports.items():
        console.print(f"[bold]{name}[/bold] (checked in {report.check_s:.0f} s)")
        for line in report.lines():
            console.print(line, markup=False, highlight=False)
    if args.candidates:
        from rapid.motion.free_ik import candidate_study
        from rapid.plan.templates import ioniq5
        from rapid.run.audit_bench import twin_fasteners
        from rapid.skills.removal import task_pose

        fasteners = twin_fasteners(spec, ioniq5(spec), steps, seed=args.seed)
        rows = candidate_study(spec, fasteners, task_pose=task_pose)
        med = statistics.median
        console.print(
            f"collision-free IK choice over {len(rows)} fasteners (4 yaws, margin 5 mm, cover on): "
            f"candidates median {med(r.candidates for r in rows):g}, free "
            f"{med(r.free for r in rows):g}, free with a free approach "
            f"{med(r.free_approach for r in rows):g} (fewest {min(r.free_approach for r in rows)}); "
            f"the IK's closest free with its approach at yaw 0: "
            f"{sum(r.closest_ok for r in rows)}; chosen for "
            f"{sum(r.chosen_rank is not None for r in rows)}; choice wall time median "
            f"{1000 * med(r.choose_s for r in rows):.1f} ms, max "
            f"{1000 * max(r.choose_s for r in rows):.0f} ms per fastener"
        )
        out["candidates"] = [r.__dict__ for r in rows]
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=float) + "\n")
        console.print(f"wrote {args.json}")
    return 0


def _register_fault_bench(bench_sub: argparse._SubParsersAction) -> None:
    from rapid.run.fault_bench import FAULT_KINDS

    f = bench_sub.add_parser(
        "faults",
        help="the main job with each simulator fault injected at a seeded moment, then resumed",
        description=(
            "Runs the main job on the twin (sockets, simulated time) on a small plan: once "
            "uninterrupted (the reference), then per trial with one fault (drop, delay, malformed "
            "reply, stall, disconnect, encoder jump) injected into the gantry's or the "
            "nut-runner's simulator at a seeded moment while that device moves. Checks that the "
            "job stops the devices and pauses with one message naming the device, that nothing "
            "moves after the fault, and that --resume ends in the reference's final part states "
            "with no record lost and no part removed twice."
        ),
    )
    f.add_argument("--trials", type=int, default=2, help="trials per fault kind (default 2)")
    f.add_argument("--seed", type=int, default=0, help="seed of the fault moments (default 0)")
    f.add_argument("--pack-seed", type=int, default=1, help="twin pack seed (default 1)")
    f.add_argument("--parts", type=int, default=3, help="fasteners in the small plan (default 3)")
    f.add_argument(
        "--kinds",
        default=",".join(FAULT_KINDS),
        help=f"comma-separated fault kinds (default {','.join(FAULT_KINDS)})",
    )
    f.add_argument("--workers", type=int, default=1, help="trial processes (default 1)")
    f.add_argument("--json", metavar="PATH", help="write the trials and the summary as JSON")
    f.set_defaults(handler=_bench_faults)


def _bench_faults(args: argparse.Namespace) -> int:
    import json
    import sys
    import time

    from rich.console import Console
    from rich.table import Table

    from rapid.campaign.runner import Trial, run_campaign
    from rapid.errors import ValidationError
    from rapid.run.fault_bench import (
        FAULT_KINDS,
        REFERENCE,
        FaultTrialConfig,
        fault_trial,
        plan_trials,
        summarise,
        trial_ok,
    )

    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    unknown = [k for k in kinds if k not in FAULT_KINDS]
    if unknown or not kinds:
        raise ValidationError(
            f"unknown fault kind(s) {unknown}; choose from {', '.join(FAULT_KINDS)}", "--kinds"
        )
    for name in ("trials", "parts", "workers"):
        if getattr(args, name) < 1:
            raise ValidationError(f"must be >= 1, got {getattr(args, name)}", f"--{name}")
    # bound to this stdout: a trial captures what its job prints by swapping sys.stdout
    console = Console(file=sys.stdout)
    t0 = time.perf_counter()
    ref_cfg = FaultTrialConfig(REFERENCE, seed=args.pack_seed, parts=args.parts)
    reference = fault_trial(ref_cfg)
    if reference["exit_code"] != 0:
        console.print(f"the reference run did not finish (exit {reference['exit_code']})")
        return 1
    configs = plan_trials(
        reference, trials=args.trials, seed=args.seed, kinds=kinds, pack_seed=args.pack_seed,
        parts=args.parts,
    )  # fmt: skip
    trials = [
        Trial(f"{c.kind}/{c.device}/at={c.at_s:.3f}/{i}", fault_trial, c)
        for i, c in enumerate(configs)
    ]
    campaign = run_campaign(trials, workers=args.workers, label="faults", console=console)
    results = []
    for rec in campaign.records:
        if rec.ok:
            results.append(rec.result)
        else:
            console.print(f"[red]trial {rec.key} failed:[/red] {rec.error.splitlines()[0]}")
    rows = summarise(results, reference)
    table = Table(
        title=f"faults: {len(results)} trials, seed {args.seed}, pack seed {args.pack_seed}"
    )
    for col in ("fault", "devices", "injected", "paused, 1 message", "recovered", "records lost",
                "repeated removals", "motion after fault"):  # fmt: skip
        table.add_column(col)
    for kind, row in rows.items():
        devices = ", ".join(f"{d} {n}" for d, n in row["devices"].items())
        table.add_row(kind, devices, *(str(row[k]) for k in (
            "injected", "paused_one_message", "recovered", "records_lost", "repeated_removals",
            "motion_after_fault")))  # fmt: skip
    console.print(table)
    for r in results:
        ok = trial_ok(r, reference)
        if not all(ok.values()):
            bad = ", ".join(k for k, v in ok.items() if not v)
            console.print(f"  {r['config']['kind']}/{r['config']['device']} at "
                          f"{r['config']['at_s']} s: [red]{bad}[/red]; {r.get('paused_lines')}")  # fmt: skip
    wall = time.perf_counter() - t0
    console.print(f"wall {wall:.0f} s ({len(results) + 1} jobs with their resumes)")
    if args.json:
        Path(args.json).write_text(
            json.dumps({"reference": reference, "trials": results, "summary": rows}, indent=2)
            + "\n"
        )
        console.print(f"wrote {args.json}")
    good = all(all(trial_ok(r, reference).values()) for r in results)
    return 0 if good and len(results) == len(trials) else 1
