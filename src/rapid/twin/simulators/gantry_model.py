"""The gantry axis's motion: trapezoidal profiles, travel limits, stall and encoder faults.

Time is read from `clock` (default `time.monotonic`) and the state advanced lazily in 1 ms steps, so
the model needs no thread and tests can drive it with a fake clock. Units: m, m/s, m/s^2.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

__all__ = ["GantryAxis"]

_DT = 1e-3
_MAX_CATCHUP_S = 60.0


class GantryAxis:
    """One linear axis with limits `[0, travel_m]`, `vmax`, `amax` and an encoder of `resolution_m`."""

    def __init__(
        self,
        travel_m: float,
        vmax_m_s: float,
        amax_m_s2: float,
        resolution_m: float = 1e-3,
        position_m: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.travel_m = travel_m
        self.vmax = vmax_m_s
        self.amax = amax_m_s2
        self.resolution_m = resolution_m
        self.clock = clock
        self.p = position_m
        self.v = 0.0
        self.target: float | None = None
        self.speed = vmax_m_s
        self.default_speed = vmax_m_s
        self.homed = True  # absolute encoder: the position is known at power-up
        self.fault: str | None = None
        self.stall_after_m: float | None = None
        self.encoder_after_m: float | None = None
        self._encoder_p: float | None = None  # last valid reading after an encoder fault
        self._encoder_offset = 0.0  # a jump of the reading (a glitch), until `reset()`
        self._latch_at_rest: str | None = None  # a fault latched once a braking stop ends
        self._t = clock()

    # ---- state ---------------------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        return self.target is not None and (abs(self.target - self.p) > 1e-9 or abs(self.v) > 1e-9)

    def encoder_m(self) -> float:
        """The encoder reading [m], quantised to its resolution."""
        p = (self._encoder_p if self._encoder_p is not None else self.p) + self._encoder_offset
        return round(p / self.resolution_m) * self.resolution_m

    # ---- commands ------------------------------------------------------------------------------
    def move(self, target_m: float, speed_m_s: float | None = None) -> None:
        self.advance()
        self._latch_at_rest = None
        self.target = target_m
        self.speed = speed_m_s if speed_m_s is not None else self.default_speed

    def home(self) -> None:
        self.move(0.0, self.default_speed)
        self.homed = True

    def stop(self, latch: str | None = None) -> None:
        """Brake at `amax` to a standstill; `latch`: a fault code latched once at rest."""
        self.advance()
        if self.target is None:
            return
        self.target = self.p + self.v * abs(self.v) / (2.0 * self.amax)
        self.target = min(max(self.target, 0.0), self.travel_m)
        if latch is not None and self.fault is None:
            self._latch_at_rest = latch
            self._latch_if_at_rest()

    def _latch_if_at_rest(self) -> None:
        if self._latch_at_rest is not None and not self.moving:
            self.fault, self._latch_at_rest = self._latch_at_rest, None

    def halt(self, fault: str) -> None:
        """A fault: the drive stops at once and latches `fault`."""
        self.advance()
        self.v = 0.0
        self.target = self.p
        self.fault = fault

    def jump(self, delta_m: float) -> None:
        """The encoder reading jumps by `delta_m` while the carriage stays where it is: the
        position loop sees a following error beyond any profile, stops the drive at once and
        latches `ENCODER` (the reading stays off until `reset()`)."""
        self._encoder_offset += delta_m
        self.halt("ENCODER")

    def reset(self) -> None:
        self.advance()
        self.fault = None
        self._latch_at_rest = None
        self._encoder_p = None
        self._encoder_offset = 0.0
        self.stall_after_m = None
        self.encoder_after_m = None

    # ---- integration ---------------------------------------------------------------------------
    def advance(self) -> None:
        now = self.clock()
        if self.fault or not self.moving:
            self._t = now
            self._latch_if_at_rest()
            return
        # whole steps of exactly _DT (the braking law assumes a constant step); the remainder
        # (< 1 ms) is carried to the next call
        if now - self._t > _MAX_CATCHUP_S:
            self._t = now - _MAX_CATCHUP_S
        n = int((now - self._t) / _DT + 1e-9)
        self._t += n * _DT
        for _ in range(n):
            if not self._step(_DT):
                self._t = now
                break
        self._latch_if_at_rest()

    def _step(self, dt: float) -> bool:
        assert self.target is not None
        d = self.target - self.p
        sign = 1.0 if d > 0 else -1.0
        # the fastest speed from which the axis can still stop at the target in steps of dt
        adt = self.amax * dt
        v_brake = adt * (math.sqrt(0.25 + 2.0 * abs(d) / (adt * dt)) - 0.5) if dt > 0 else 0.0
        v_des = sign * min(self.speed, v_brake)
        dv = min(max(v_des - self.v, -self.amax * dt), self.amax * dt)
        self.v += dv
        step = self.v * dt
        if step * d > 0 and abs(step) >= abs(d) and abs(self.v) <= 1.5 * self.amax * dt:
            step = d
            self.p = self.target
            self.v = 0.0
        else:
            self.p += step
        if self.stall_after_m is not None:
            self.stall_after_m -= abs(step)
            if self.stall_after_m <= 0:
                self.stall_after_m = None
                self.v, self.target, self.fault = 0.0, self.p, "STALL"
                return False
        if self.encoder_after_m is not None:
            self.encoder_after_m -= abs(step)
            if self.encoder_after_m <= 0:
                self.encoder_after_m = None
                self._encoder_p = self.p
                self.v, self.target, self.fault = 0.0, self.p, "ENCODER"
                return False
        if not -1e-3 <= self.p <= self.travel_m + 1e-3:
            self.p = min(max(self.p, 0.0), self.travel_m)
            self.v, self.target, self.fault = 0.0, self.p, "LIMIT"
            return False
        return self.moving
