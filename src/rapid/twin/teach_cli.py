"""`rapid teach`: teach fastener poses (source = taught) on a twin cell.

A command is a composition root: this one picks the twin (`rapid.run.cells.twin_session`) and its operator
(`rapid.twin.teach.teach_twin`); the jog console itself (`rapid.skills.teach.jog_console`) works on
any cell. Heavy imports stay in the handler so `rapid --help` is instant.
"""

from __future__ import annotations

import argparse

from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teach", help="teach fastener poses (source = taught) on the twin")
    p.add_argument("--db", default="out/rapid.sqlite", help="store (default: out/rapid.sqlite)")
    p.add_argument("--step", default="s02", help="step whose fasteners to teach (default s02)")
    p.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    p.add_argument("--motion", choices=MOTION_MODES, default=DEFAULT_MOTION,
                   help="the arm's moves between fasteners: planned and collision-checked "
                        "(default) or direct, unchecked joint moves (docs/motion.md)")  # fmt: skip
    p.add_argument("--jog", action="store_true",
                   help="jog by hand: 'x|y|z <metres>' moves the TCP, 'record <part>' stores it, "
                        "'quit' ends (default: the twin's operator teaches every fastener)")  # fmt: skip
    p.set_defaults(handler=_teach)


def _teach(args: argparse.Namespace) -> int:
    import sys

    from rapid.run.cells import twin_session
    from rapid.skills.operator import ScriptedOperator
    from rapid.skills.teach import jog_console
    from rapid.twin.teach import teach_twin

    with twin_session(args.db, seed=args.seed, operator=ScriptedOperator()) as s:
        s.cell.motion_mode = args.motion
        if args.jog:
            n = jog_console(s, sys.stdin)
            print(f"taught {n} pose(s) into {args.db}")
            return 0
        ids = [p.id for p in s.list_parts(step=args.step) if p.kind in ("screw", "nut", "bolt")]
        taught = teach_twin(s, ids, seed=args.seed)
    print(f"taught {len(taught)} of {len(ids)} fasteners of step {args.step} into {args.db}")
    return 0
