"""`rapid bench packs`: `rapid run --plan P` on pack models, judged by the twin's truth."""

from __future__ import annotations

import argparse

__all__ = ["register_bench"]


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    b = bench_sub.add_parser(
        "packs",
        help="rapid run on pack models (templates, generic:S, plan or pack files), judged by the "
        "twin's truth",
        description="Runs the main job (rapid run --plan P) on each pack at each seed on a fresh "
        "twin and judges it from the twin's truth: fasteners of the robot steps, removed by the "
        "robot, removed in truth, false successes, executed TCP samples outside the workspace "
        "envelope, simulated cover time.",
    )
    b.add_argument(
        "packs",
        nargs="+",
        help="template names (ioniq5, compact_stepped, long_recessed), generic:S, or plan / pack "
        "description files",
    )
    b.add_argument("--seeds", default="0", help="twin pack seeds, comma-separated (default 0)")
    b.add_argument("--steps", default=None, help="step ids (default: the robot's fastener steps)")
    b.add_argument("--strategy", default="servo_retry")
    b.add_argument("--max-parts", type=int, default=None, help="at most N parts per step")
    b.add_argument("--json", default=None, metavar="PATH")
    b.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from rich.console import Console

    from rapid.errors import ConfigError
    from rapid.plan.io import dumps_plan
    from rapid.plan.templates import plan_for
    from rapid.run.packs_bench import run_packs_bench

    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds: integers, comma-separated, got {args.seeds!r}") from None
    if not seeds:
        raise ConfigError("--seeds: give at least one seed")
    steps = tuple(s for s in args.steps.split(",") if s) if args.steps else None
    plans = [plan_for(p) for p in args.packs]  # every name checked before anything runs
    console = Console()
    with tempfile.TemporaryDirectory() as d:
        paths = []
        for k, plan in enumerate(plans):
            path = Path(d) / f"{k}-{plan.id}.json"
            path.write_text(dumps_plan(plan))
            paths.append(str(path))

        def show(r: dict) -> None:
            if "error" in r:
                console.print(f"{r['pack']} seed {r['seed']}: refused: {r['error']}")
                return
            console.print(
                f"{r['pack']} seed {r['seed']}: {r['removed_by_robot']}/{r['fasteners']} removed "
                f"by the robot ({r['truth_removed']} in truth), {r['false_successes']} false "
                f"successes, {r['tcp_outside_envelope']}/{r['tcp_samples']} TCP samples outside "
                f"the envelope, cover {r['cover_min']:.2f} min, {r['wall_s']:.0f} s wall",
                highlight=False,
            )

        rows = run_packs_bench(
            paths,
            seeds,
            steps=steps,
            strategy=args.strategy,
            max_parts=args.max_parts,
            json_path=args.json,
            progress=show,
        )
    done = [r for r in rows if "error" not in r]
    n = sum(r["fasteners"] for r in done)
    removed = sum(r["removed_by_robot"] for r in done)
    console.print(
        f"all: {removed}/{n} = {removed / max(n, 1):.2%} removed by the robot, "
        f"{sum(r['false_successes'] for r in done)} false successes, "
        f"{sum(r['tcp_outside_envelope'] for r in done)} TCP samples outside the envelope"
        + (f"; {len(rows) - len(done)} job(s) refused" if len(done) < len(rows) else "")
    )
    return 0 if len(done) == len(rows) else 1
