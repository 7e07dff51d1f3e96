"""`rapid sim ...`: the digital twin's commands.

`sim up` (the device simulators as servers) lives in `rapid.twin.sim_up_cli`; `sim snapshot` (a
rendered frame of the pack) in `rapid.twin.snapshot_cli`. Each module has `register(sim_sub)`.
"""

from __future__ import annotations

import argparse
import importlib

SIM_COMMAND_MODULES = ("rapid.twin.sim_up_cli", "rapid.twin.snapshot_cli")


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the digital twin: device simulators and rendered frames")
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="ACTION")
    sim_sub.required = True
    for name in SIM_COMMAND_MODULES:
        importlib.import_module(name).register(sim_sub)
