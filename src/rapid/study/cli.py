"""`rapid study`: a parameter sweep of the removal strategies on the twin (`rapid.study.sweep`)."""

from __future__ import annotations

import argparse

from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    from rapid.campaign.options import add_campaign_options
    from rapid.study.sweep import SWEEPABLE

    names = "; ".join(f"{k}: {v[1]}" for k, v in SWEEPABLE.items())
    p = sub.add_parser(
        "study",
        help="sweep the twin's error model / the skills' parameters x strategies x packs",
        description=f"Swept parameters (--sweep NAME=V1,V2,..., repeatable: a grid): {names}.",
    )
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="a swept parameter and its values (repeat for a grid)",
    )
    p.add_argument(
        "--strategies",
        default="vision,servo,servo_retry",
        help="comma-separated removal strategies (default vision,servo,servo_retry)",
    )
    p.add_argument("--packs", type=int, default=20, help="pack seeds per point (default 20)")
    p.add_argument("--seed", type=int, default=0, help="first pack seed (default 0)")
    p.add_argument("--step", default="s02")
    p.add_argument("--max-parts", type=int, default=None, help="only the first N fasteners")
    p.add_argument("--out", default="out/study", help="table and plots (default out/study)")
    p.add_argument("--json", default=None, help="also write the rows to this file")
    p.add_argument("--no-plots", action="store_true", help="table only")
    p.add_argument("--motion", choices=MOTION_MODES, default=DEFAULT_MOTION,
                   help="the cell's motion in every trial (default planned; docs/motion.md)")  # fmt: skip
    add_campaign_options(p)
    p.set_defaults(handler=_study)


def _study(args) -> int:
    import json
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from rapid.campaign.options import campaign_options
    from rapid.campaign.runner import run_campaign
    from rapid.study.sweep import (
        Study,
        parse_sweep,
        plot_study,
        study_trials,
        summarise_study,
        write_table,
    )

    sweeps = parse_sweep(args.sweep)
    strategies = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    study = Study(strategies, sweeps, args.packs, args.seed, args.step, args.max_parts, args.motion)
    trials = study_trials(study)  # validates every point before anything runs
    out = Path(args.out)
    opts = campaign_options(args, "study", trials)
    if not args.results:  # the study's own folder: `--out` names the whole study
        opts["results_path"] = out / "trials.jsonl"
    con = Console()
    con.print(
        f"rapid study: {', '.join(strategies)} x {len(study.points())} point(s) x "
        f"{args.packs} pack(s) = {len(trials)} trials; results {opts['results_path']}"
    )
    done = run_campaign(trials, console=con, **opts)
    con.print(
        f"campaign: {len(done.executed)} of {len(trials)} trials run on {done.backend} "
        f"({done.workers} workers) in {done.wall_s:.1f} s wall, "
        f"{len(done.failures)} failed"
    )
    rows = summarise_study(study, done.records)
    paths = write_table(rows, out)
    if not args.no_plots and sweeps:
        paths += plot_study(study, rows, out)
    t = Table(title="rapid study (95 % CI over packs)")
    for c in ("strategy", *sweeps, "packs", "success %", "CI", "cover min", "CI"):
        t.add_column(c)
    for r in rows:
        if "success_rate" not in r:
            t.add_row(r["strategy"], *(str(r[k]) for k in sweeps), "0", "-", "-", "-", "-")
            continue
        t.add_row(
            r["strategy"],
            *(str(r[k]) for k in sweeps),
            str(r["packs"]),
            f"{100 * r['success_rate']:.1f}",
            f"{100 * r['success_ci_low']:.1f}-{100 * r['success_ci_high']:.1f}",
            f"{r['cover_min']:.2f}",
            f"{r['cover_ci_low']:.2f}-{r['cover_ci_high']:.2f}",
        )
    con.print(t)
    con.print("wrote " + ", ".join(str(p) for p in paths))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 1 if done.failures else 0
