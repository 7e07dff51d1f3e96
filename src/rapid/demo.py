"""`rapid demo`: the main job on a fresh twin pack (scan, register, remove steps 1-2 of the cover).

The body lives in `rapid.skills.demo` (`run_demo`); this module keeps the command's registration.
Writes the store, `report.md`, `report.json` and `cover_map.png` into `--out`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "run_demo"]

DEFAULT_DEMO_DIR = "out/demo"


def register(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser(
        "demo", help="scan a fresh twin pack and remove the top cover's fasteners (steps 1-2)"
    )
    demo.add_argument(
        "--out", default=DEFAULT_DEMO_DIR, help=f"output folder (default: {DEFAULT_DEMO_DIR})"
    )
    demo.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    demo.add_argument("--resume", action="store_true", help="continue the store in --out")
    demo.add_argument("--steps", default="s01,s02", help="steps to run (default s01,s02)")
    demo.add_argument("--strategy", default="servo_retry",
                      choices=["taught", "vision", "servo", "servo_retry"])  # fmt: skip
    demo.add_argument("--max-parts", type=int, default=None, help="at most N parts per step")
    demo.add_argument("--interactive", action="store_true", help="ask the operator on the terminal")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")
    demo.add_argument(
        "--console",
        nargs="?",
        type=int,
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the operator's web console on 127.0.0.1:PORT (default 8765) during the run: "
        "operator requests are answered there, and the run can be paused, resumed or stopped",
    )
    demo.set_defaults(handler=_handler)


def _handler(args) -> int:
    from rapid.errors import ConfigError

    if args.console is not None:
        if not 0 <= args.console <= 65535:
            raise ConfigError(f"--console PORT must be in [0, 65535], got {args.console}")
        if args.interactive:
            raise ConfigError("--console and --interactive are alternatives: the operator is asked "
                              "in the console or on the terminal")  # fmt: skip
    return run_demo(
        Path(args.out),
        seed=args.seed,
        resume=args.resume,
        steps=tuple(s.strip() for s in args.steps.split(",") if s.strip()),
        interactive=args.interactive,
        max_parts=args.max_parts,
        strategy=args.strategy,
        progress=not args.no_progress,
        console_port=args.console,
    )


def run_demo(out_dir: Path, **kwargs) -> int:
    from rapid.skills.demo import run_demo as _run

    return _run(Path(out_dir), **kwargs)
