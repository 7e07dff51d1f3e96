"""A `rapid sim` sub-command (not yet added)."""

from __future__ import annotations

import argparse


def register(sim_sub: argparse._SubParsersAction) -> None:
    """Add the sub-command under `rapid sim` (none yet)."""
