"""CLI of the skills: `rapid bench removal` (heavy imports in the handler).

`rapid teach` picks the twin, so it lives with it (`rapid.twin.teach_cli`)."""

from __future__ import annotations

import argparse

from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES

__all__ = ["register_bench"]


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("removal", help="fastener removal per strategy (simulated time)")
    p.add_argument("--strategies", default="taught,taught_2.5in,vision,servo,servo_retry",
                   help="comma-separated: taught, taught_2.5in, vision, servo, servo_retry")  # fmt: skip
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--step", default="s02")
    p.add_argument("--max-parts", type=int, default=None, help="only the first N fasteners")
    p.add_argument("--json", default=None, help="write the rows to this file")
    p.add_argument("--motion", choices=MOTION_MODES, default=DEFAULT_MOTION,
                   help="the cell's motion: planned and collision-checked (default) or direct, "
                   "unchecked joint moves (docs/motion.md)")  # fmt: skip
    p.add_argument("--coordinated", action="store_true",
                   help="planned motion moves the gantry and the arm together (the twin can, the "
                   "real cell cannot): what the gantry-only / arm-only split costs")  # fmt: skip
    p.add_argument("--audit", action=argparse.BooleanOptionalAction, default=None,
                   help="check every executed motion in the collision model (the collisions "
                   "column; default: with --motion planned)")  # fmt: skip
    from rapid.campaign.options import add_campaign_options

    add_campaign_options(p)
    p.set_defaults(handler=_bench)


def _bench(args) -> int:
    from rapid.campaign.options import campaign_options
    from rapid.errors import ValidationError
    from rapid.skills.bench import BENCH_STRATEGIES, removal_trials, run_bench

    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    bad = [s for s in strategies if s not in BENCH_STRATEGIES]
    if bad or not strategies:
        raise ValidationError(f"unknown strategies {bad}; use {BENCH_STRATEGIES}", "--strategies")
    if args.trials < 1:
        raise ValidationError("must be >= 1", "--trials")
    audit = args.motion == "planned" if args.audit is None else args.audit
    motion = {"motion": args.motion, "split_gantry": not args.coordinated, "audit": audit}
    plan = removal_trials(
        strategies, args.trials, args.seed, step=args.step, max_parts=args.max_parts, **motion
    )
    run_bench(strategies, args.trials, args.seed, step=args.step, max_parts=args.max_parts,
              json_path=args.json, campaign=campaign_options(args, "removal", plan),
              **motion)  # fmt: skip
    return 0
