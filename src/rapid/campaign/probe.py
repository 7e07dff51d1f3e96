"""A probe trial: a fixed amount of seeded numeric work, to measure a backend's overhead per
trial (`rapid.campaign.overhead`) and to test the runner without a twin.

`probe_trial(ProbeConfig(seed, iterations))` draws from a seeded generator and reduces it
`iterations` times (CPU-bound, ~1 ms per 20 iterations on a desktop core); its result depends
on the seed and the iterations only. `environment_trial(names)` returns those environment
variables as the trial sees them (what a worker's thread limits are). `journal_dir`, when set, gets one empty file per execution
(`<key>.<pid>.<n>`), so a test can count how often each trial really ran.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ProbeConfig", "probe_trial", "environment_trial"]


@dataclass(frozen=True)
class ProbeConfig:
    seed: int
    iterations: int = 1
    fail: bool = False
    journal_dir: str | None = None


def probe_trial(cfg: ProbeConfig) -> dict:
    if cfg.journal_dir is not None:
        d = Path(cfg.journal_dir)
        n = len(list(d.glob(f"{cfg.seed}.*")))
        (d / f"{cfg.seed}.{os.getpid()}.{n}").touch()
    if cfg.fail:
        raise ValueError(f"probe {cfg.seed} asked to fail")
    rng = np.random.default_rng(cfg.seed)
    acc = 0.0
    x = rng.normal(size=2000)
    for _ in range(cfg.iterations):
        x = np.sin(x) * 1.0001 + 0.01
        acc += float(x @ x)
    return {"seed": cfg.seed, "value": acc, "first": float(x[0])}


def environment_trial(names: tuple[str, ...]) -> dict:
    return {name: os.environ.get(name) for name in names}
