"""`rapid bench ...` commands of rapid.sequencing: `rapid bench tsp`."""

from __future__ import annotations

import argparse

__all__ = ["register_bench"]


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    """Add `rapid bench tsp` under `rapid bench`."""
    p = bench_sub.add_parser(
        "tsp",
        help="task ordering: LKH vs OR-Tools vs nearest neighbour vs the best tour known",
        description=(
            "Order n tasks from the home configuration (open path) with every solver; report tour "
            "length, gap to the best tour known and median solve time. n = 68: the Ioniq 5 "
            "top-cover fasteners; n < 68: a seeded subset of them; n > 68: seeded random points "
            "over the cover."
        ),
    )
    p.add_argument("--n", type=int, default=68, help="number of tasks (default 68)")
    p.add_argument("--seed", type=int, default=0, help="instance / LKH seed (default 0)")
    p.add_argument(
        "--cost",
        choices=("euclidean", "joint"),
        default="euclidean",
        help="edge weights: TCP distance [m] (default) or the IK's weighted joint distance d_J",
    )
    p.add_argument("--repeats", type=int, default=5, help="runs per solver (default 5)")
    p.add_argument(
        "--ortools-limits",
        type=float,
        nargs="+",
        default=[0.2, 1.0],
        metavar="S",
        help="OR-Tools time limits to measure [s] (default 0.2 1.0)",
    )
    p.add_argument(
        "--best-s", type=float, default=10.0, help="long OR-Tools run for the best tour [s]"
    )
    p.add_argument("--best-lkh-runs", type=int, default=50, help="LKH runs for the best tour")
    p.add_argument(
        "--certify-s",
        type=float,
        default=60.0,
        help="time for the integer program that proves the best tour optimal [s]; 0 skips",
    )
    p.add_argument("--closed", action="store_true", help="closed tours back to the depot")
    p.add_argument("--json", metavar="PATH", help="write the rows as JSON")
    p.set_defaults(handler=_bench_tsp)


def _bench_tsp(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from rapid.errors import ValidationError
    from rapid.sequencing.bench import run_tsp_bench

    if not args.best_s > 0:
        raise ValidationError(f"must be > 0, got {args.best_s}", path="--best-s")
    if any(not s > 0 for s in args.ortools_limits):
        raise ValidationError(f"must be > 0, got {args.ortools_limits}", path="--ortools-limits")
    if not args.certify_s >= 0:
        raise ValidationError(f"must be >= 0, got {args.certify_s}", path="--certify-s")
    if args.best_lkh_runs < 1:
        raise ValidationError(f"must be >= 1, got {args.best_lkh_runs}", path="--best-lkh-runs")

    err = Console(stderr=True)
    console = Console()
    if not console.is_terminal:  # files and pipes get the whole table
        console = Console(width=110)
    with err.status("rapid bench tsp") as status:
        inst, rows = run_tsp_bench(
            args.n,
            args.seed,
            cost=args.cost,
            repeats=args.repeats,
            ortools_limits_s=args.ortools_limits,
            best_s=args.best_s,
            best_lkh_runs=args.best_lkh_runs,
            certify_s=args.certify_s,
            closed=args.closed,
            progress=lambda msg: status.update(f"rapid bench tsp: {msg}"),
        )
    route = "closed tour" if args.closed else "open path from the depot"
    console.print(
        f"tsp: n={args.n} seed={args.seed} cost={args.cost} repeats={args.repeats} "
        f"({inst.source}; {route}; "
        f"depot = TCP at q_home {[round(v, 3) for v in inst.p_world_depot.tolist()]} m)"
    )
    table = Table()
    joint = args.cost == "joint"
    cols = ["solver", "limit s", *(["tour d_J"] if joint else []), "tour m", "gap"]
    for col in [*cols, "worst gap", "solve s", "default"]:
        table.add_column(
            col, justify="left" if col in ("solver", "default") else "right", no_wrap=True
        )
    for r in rows:
        limit = r.get("time_limit_s")
        table.add_row(
            r["solver"],
            "" if limit is None else f"{limit:g}",
            *([f"{r['tour_cost']:.4f}"] if joint else []),
            f"{r['tour_m']:.4f}",
            f"{100 * r['gap_to_best']:.2f} %",
            f"{100 * r['gap_worst']:.2f} %",
            f"{r['solve_s']:.4f}",
            "yes" if r["default"] else "",
        )
    console.print(table)
    console.print("gap: median tour over the best known; solve s: median wall time per solve")
    best = rows[-1]
    proven = " (proven optimal)" if best["proven_optimal"] else ""
    console.print(f"best_known{proven}: {best['source']}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
        console.print(f"wrote {args.json}")
    return 0
