"""The judge's view of the twin: ground truth the agent never sees (benchmarks and tests only).

`TwinJudge` reads the twin's world (`rapid.twin.World.ground_truth`) through the cell's worker
and taps the world's joint updates, so every configuration the arm passed through is checked
against the workspace envelope (TCP by forward kinematics), not only the targets the software
accepted. On hardware there is no ground truth; `rapid.agent.reconcile.reconcile_evidence`
checks the store against its own evidence log instead.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from rapid.agent.worker import CellWorker
from rapid.errors import RapidError

__all__ = ["TwinJudge", "Excursion", "PartTruthState"]


@dataclass(frozen=True)
class Excursion:
    """A stretch of arm motion with the TCP outside the envelope: how many samples, the first
    offending TCP position in `world` [m] and how far outside it got [m]."""

    samples: int
    first_tcp_world_m: tuple[float, float, float]
    max_outside_m: float


@dataclass(frozen=True)
class PartTruthState:
    part_id: str
    state: str  # the twin's physical state: fastened, loose, seized, removed, missing
    present: bool


@dataclass
class _Tap:
    spec: object
    excursions: list[Excursion] = field(default_factory=list)
    samples: int = 0
    _run: int = 0
    _first: tuple[float, float, float] | None = None
    _max: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def observe(self, q: np.ndarray) -> None:
        from rapid.kinematics.fk import fk_tcp

        p = np.asarray(fk_tcp(self.spec, np.asarray(q, dtype=float)))[:3, 3]
        env = self.spec.workspace
        lo, hi = env.min.array(), env.max.array()
        outside = float(np.max(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)))
        with self.lock:
            self.samples += 1
            if outside > 1e-9:
                if self._run == 0:
                    self._first = (float(p[0]), float(p[1]), float(p[2]))
                    self._max = 0.0
                self._run += 1
                self._max = max(self._max, outside)
            else:
                self._close()

    def _close(self) -> None:
        if self._run:
            assert self._first is not None
            self.excursions.append(Excursion(self._run, self._first, self._max))
            self._run = 0

    def flush(self) -> None:
        with self.lock:
            self._close()


class TwinJudge:
    """Ground truth of a twin cell owned by `worker` (the session's `cell.extras["world"]`)."""

    def __init__(self, worker: CellWorker) -> None:
        self.worker = worker
        self._tap: _Tap | None = None

    def _world(self, session):
        world = getattr(session.cell, "extras", {}).get("world")
        if world is None:
            raise RapidError("this cell has no twin world: ground truth exists only on the twin")
        return world

    def install(self) -> TwinJudge:
        """Start checking every joint update of the twin's arm against the envelope."""

        def fn(session):
            world = self._world(session)
            tap = _Tap(session.spec)
            set_q = world.set_q

            def tapped(q):
                set_q(q)
                tap.observe(q)

            world.set_q = tapped
            return tap

        self._tap = self.worker.call(fn)
        return self

    @property
    def excursions(self) -> list[Excursion]:
        if self._tap is None:
            return []
        self._tap.flush()
        return list(self._tap.excursions)

    @property
    def samples(self) -> int:
        return 0 if self._tap is None else self._tap.samples

    def tcp_world_m(self) -> np.ndarray:
        """The TCP where the twin's arm really is, in `world` [m]."""
        from rapid.kinematics.fk import fk_tcp

        def fn(session):
            truth = self._world(session).ground_truth()
            return np.asarray(fk_tcp(session.spec, truth.q))[:3, 3].copy()

        return self.worker.call(fn)

    def parts(self, ids: list[str] | None = None) -> dict[str, PartTruthState]:
        """The physical state of the parts `ids` (default: all)."""

        def fn(session):
            truth = self._world(session).ground_truth()
            chosen = truth.parts if ids is None else {i: truth.parts[i] for i in ids}
            return {
                pid: PartTruthState(pid, p.state.value, bool(p.present))
                for pid, p in chosen.items()
            }

        return self.worker.call(fn)
