"""`rapid bench ...` commands of rapid.motion."""

from __future__ import annotations

import argparse


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    """Add this package's benchmarks under `rapid bench` (none yet)."""
