"""`rapid ...`: the command line.

Each package contributes its commands through a small `register(subparsers)` function in its own
`cli.py` (heavy imports stay inside the handlers so `rapid --help` is instant). Benchmarks hang under
`rapid bench` through `register_bench(bench_subparsers)`. A handler returns an exit code.

Numbers on the command line are finite: every option declared `type=float` is read by
`finite_float` (`nan`, `inf` refused by argparse with a one-line usage error), whichever module
declared it.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Sequence

from rapid import __version__
from rapid.errors import RapidError

__all__ = ["main", "build_parser", "finite_float"]

# Modules with `register(subparsers)`; add yours here.
COMMAND_MODULES: tuple[str, ...] = (
    "rapid.cell.cli",
    "rapid.plan.cli",
    "rapid.store.cli",
    "rapid.twin.cli",
    "rapid.run.cli",
    "rapid.perception.cli",
    "rapid.twin.scan_cli",
    "rapid.twin.teach_cli",
    "rapid.agent.cli",
    "rapid.hmi.cli",
    "rapid.logs.cli",
    "rapid.bridge.cli",
    "rapid.study.cli",
)
# Modules with `register_bench(bench_subparsers)`.
BENCH_MODULES: tuple[str, ...] = (
    "rapid.kinematics.cli",
    "rapid.motion.cli",
    "rapid.sequencing.cli",
    "rapid.perception.cli",
    "rapid.skills.cli",
    "rapid.agent.cli",
    "rapid.run.cli",
    "rapid.hmi.cli",
    "rapid.run.packs_cli",
)


def finite_float(text: str) -> float:
    """An option's number: a finite float (argparse reports anything else in one line)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a finite number")
    return value


def _finite_floats(parser: argparse.ArgumentParser) -> None:
    for action in parser._actions:
        if action.type is float:
            action.type = finite_float
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                _finite_floats(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rapid",
        description="RAPID: robotic disassembly of EV battery packs (digital twin by default).",
    )
    parser.add_argument("--version", action="version", version=f"rapid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    if BENCH_MODULES:
        bench = sub.add_parser("bench", help="reproduce the research figures on the twin")
        bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
        bench_sub.required = True
        for name in BENCH_MODULES:
            importlib.import_module(name).register_bench(bench_sub)
    _finite_floats(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return int(handler(args) or 0)
    except RapidError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `rapid cell urdf | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
