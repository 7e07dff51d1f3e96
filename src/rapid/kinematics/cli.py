"""`rapid bench ik`: the research's IK table (KDL 1 seed, KDL 50 seeds, analytical) on the twin."""

from __future__ import annotations

import argparse

__all__ = ["register_bench"]


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    """Add `rapid bench ik` under `rapid bench`."""
    from rapid.cell.cli import add_cell_argument

    p = bench_sub.add_parser(
        "ik",
        help="IK success and time: the KDL baseline vs the closed-form 7-DoF solver",
        description=(
            "Random goal poses over the battery cover, reachable by construction; all methods "
            "of the research's IK table in one process, plus batch throughput and (with --peers) "
            "the bare 6-DoF core against EAIK and ur_analytic_ik."
        ),
    )
    add_cell_argument(p)
    p.add_argument("--poses", type=int, default=1000, help="goal poses (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--kdl-poses",
        type=int,
        default=None,
        metavar="N",
        help="run the KDL rows on the first N poses only (default: all; 0 skips them)",
    )
    p.add_argument(
        "--kdl-seeds", type=int, default=50, help="seeds of the restarted KDL row (default 50)"
    )
    p.add_argument(
        "--no-kdl-best",
        dest="kdl_best",
        action="store_false",
        help="skip the best-of-all-seeds KDL row (every seed solved, lowest cost kept)",
    )
    p.add_argument(
        "--kdl-backend",
        choices=("auto", "orocos", "python"),
        default="auto",
        help="the KDL baseline: orocos (the C++ library, PyKDL), python (our re-implementation) "
        "or auto (orocos when installed; default)",
    )
    p.add_argument(
        "--batch-poses",
        type=int,
        default=10_000,
        metavar="N",
        help="poses for the batch-throughput row (default 10000; 0 skips it)",
    )
    p.add_argument(
        "--tilt-deg", type=float, default=20.0, help="socket tilt cone half-angle (default 20)"
    )
    p.add_argument(
        "--peers", action="store_true", help="also time EAIK and ur_analytic_ik (6-DoF core)"
    )
    p.add_argument("--json", metavar="PATH", default=None, help="write the results as JSON")
    p.set_defaults(handler=_bench_ik)


def _fmt_s(v: float | None) -> str:
    if v is None:
        return "-"
    if v < 1e-3:
        return f"{v * 1e6:.1f} us"
    if v < 1.0:
        return f"{v * 1e3:.2f} ms"
    return f"{v:.2f} s"


def _bench_ik(args: argparse.Namespace) -> int:
    import json
    import os
    import sys

    from rich.console import Console
    from rich.table import Table

    from rapid.cell.cli import load_cell_arg
    from rapid.errors import ConfigError
    from rapid.kinematics.bench import PAPER_ROWS, run_ik_bench

    if args.poses < 1:
        raise ConfigError(f"--poses must be >= 1, got {args.poses}")
    if args.kdl_seeds < 1:
        raise ConfigError(f"--kdl-seeds must be >= 1, got {args.kdl_seeds}")
    if not 0.0 <= args.tilt_deg < 90.0:
        raise ConfigError(f"--tilt-deg must be in [0, 90), got {args.tilt_deg}")
    spec = load_cell_arg(args)
    console = Console(stderr=False, width=None if sys.stdout.isatty() else 150)
    err = Console(stderr=True)
    cpus = os.cpu_count()
    err.print(f"rapid bench ik: seed {args.seed}, {args.poses} poses, {cpus} CPUs")
    out = run_ik_bench(
        spec,
        poses=args.poses,
        seed=args.seed,
        kdl_poses=args.kdl_poses,
        kdl_seeds=args.kdl_seeds,
        kdl_best=args.kdl_best,
        kdl_backend=args.kdl_backend,
        batch_poses=args.batch_poses,
        peers=args.peers,
        tilt_deg=args.tilt_deg,
        progress=sys.stderr.isatty(),
        log=lambda s: err.print(s),
    )
    out["config"]["cpus"] = cpus
    table = Table(title=f"IK, {args.poses} goal poses, seed {args.seed}")
    cols = ("method", "backend", "poses", "cand.", "success", "mean", "median", "p95", "poses/s", "cost",
            "manip.", "paper")  # fmt: skip
    for col in cols:
        table.add_column(
            col,
            justify="right" if col not in ("method", "paper") else "left",
            no_wrap=col != "paper",
        )
    for r in out["rows"]:
        paper = PAPER_ROWS.get(r["method"].replace(f"kdl_{args.kdl_seeds}_", "kdl_50_"))
        ptxt = f"{paper['success_pct']}%, {paper['mean_s']} s mean" if paper else ""
        table.add_row(
            r["method"],
            r.get("backend", ""),
            str(r["poses"]),
            f"{r['candidates_mean']:.1f}" if "candidates_mean" in r else "",
            f"{r['success_rate']:.2%}",
            _fmt_s(r["mean_s"]),
            _fmt_s(r["median_s"]),
            _fmt_s(r["p95_s"]),
            f"{r['poses_per_s']:,.0f}" if "poses_per_s" in r else "",
            f"{r['cost_median']:.2f}" if r.get("cost_median") is not None else "",
            f"{r['manipulability_median']:.3f}" if r.get("manipulability_median") else "",
            ptxt,
        )
    console.print(table)
    c = out["checks"]
    console.print(
        "cost: median IK cost (d_J + 1/d_ee + 1/A from q_current) of the returned configuration; "
        "manip.: its median Yoshikawa manipulability"
    )
    console.print(f"analytical: max |FK(best) - goal| = {c['analytical_max_fk_error']:.2e}")
    if "compiled_vs_numpy_median" in c:
        console.print(
            f"analytical: compiled backend {c['compiled_vs_numpy_median']:.1f}x faster than numpy "
            "(median, same run)"
        )
    if "kdl_python_vs_orocos" in c:
        a = c["kdl_python_vs_orocos"]
        same = a["same_q_rate_when_both_converged"]
        console.print(
            f"KDL re-implementation vs Orocos KDL from the same seed: converged "
            f"{a['converged_python']} vs {a['converged_orocos']} of {a['poses']}"
            + (f", same q (1e-5) on {same:.1%} of those both solved" if same is not None else "")
        )
    if "speedup_vs_kdl_many_mean" in c:
        console.print(
            f"analytical vs kdl_{args.kdl_seeds}_seeds ({out['config']['kdl_backend']}, same run): "
            f"{c['speedup_vs_kdl_many_mean']:.0f}x faster (mean), "
            f"{c['speedup_vs_kdl_many_median']:.0f}x (median)"
        )
    if "speedup_vs_kdl_many_best_mean" in c:
        console.print(
            f"analytical vs kdl_{args.kdl_seeds}_seeds_best (same run): "
            f"{c['speedup_vs_kdl_many_best_mean']:.0f}x faster (mean), "
            f"{c['speedup_vs_kdl_many_best_median']:.0f}x (median)"
        )
    if "core_vs_fastest_peer_median" in c:
        console.print(
            f"6-DoF core / fastest peer (median, same run): {c['core_vs_fastest_peer_median']:.2f}"
            f"; same solution sets: "
            + ", ".join(f"{k} {v:.1%}" for k, v in c["peer_agreement"].items())
            + (
                f", our pure-Python path {c['core_compiled_vs_python_same_rate']:.1%}"
                if "core_compiled_vs_python_same_rate" in c
                else ""
            )
        )
    console.print("paper figures: the research paper's IK table (the research cell, not ours)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
        err.print(f"wrote {args.json}")
    return 0
