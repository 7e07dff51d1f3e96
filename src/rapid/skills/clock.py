"""`CellClock`: the cell's time, as the skills account for it.

On the real cell it is the wall clock. On the twin, motions and unscrewing execute at once, so the
clock adds up what they would take: the planned trajectories' durations, the nut-runner's
simulated time, the camera's frame periods. Benchmarks report this simulated cell time, never wall
time. `breakdown` keeps the total per category (`motion`, `unscrew`, `camera`, `operator`, ...).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict

__all__ = ["CellClock"]


class CellClock:
    """Simulated (`simulated=True`) or wall-clock cell time [s]."""

    def __init__(self, simulated: bool = True) -> None:
        self.simulated = simulated
        self._lock = threading.Lock()
        self._t = 0.0
        self._t0 = time.monotonic()
        self.breakdown: dict[str, float] = defaultdict(float)

    def now(self) -> float:
        """Cell time since the clock was made [s]."""
        if self.simulated:
            with self._lock:
                return self._t
        return time.monotonic() - self._t0

    def add(self, seconds: float, what: str) -> None:
        """Account `seconds` of cell time to `what` (simulated clocks advance by it)."""
        s = max(float(seconds), 0.0)
        with self._lock:
            self.breakdown[what] += s
            if self.simulated:
                self._t += s

    def snapshot(self) -> dict[str, float]:
        with self._lock:
            return {"total_s": self.now() if not self.simulated else self._t, **self.breakdown}
