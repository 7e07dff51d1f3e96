"""What the nut-runner's socket turns against: the pluggable load of the motor model.

The twin decides at run time what the socket is seated on (`NutRunnerModel.engage(load)` /
`disengage()`); the motor model asks the load for its reaction torque every step. Angles are those of
the socket since it was engaged [rad], loosening (counter-clockwise for right-hand threads) positive;
torques [Nm] are positive when they oppose loosening.

`ThreadedFastener` is the default physical model: a socket with angular play and an elastic
engagement (bolt torsion, extension, gasket) in series with a fastener that holds until the
transmitted torque reaches its break-away torque, then turns against a prevailing (running) torque
that runs out linearly over the thread length, and is free once the thread is disengaged. A seized
fastener never breaks away, so the motor stalls.
"""

from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import StrEnum

from rapid.errors import ValidationError

__all__ = ["FastenerLoad", "ThreadedFastener", "FastenerState"]


class FastenerLoad(ABC):
    """A load on the socket. Implementations must be cheap: `torque_nm` runs at the model's rate."""

    @abstractmethod
    def torque_nm(self, socket_angle_rad: float, socket_speed_rad_s: float, dt_s: float) -> float:
        """Advance the load by `dt_s` with the socket at `socket_angle_rad` (since engagement)
        turning at `socket_speed_rad_s`; return the torque it exerts against loosening [Nm]."""

    @property
    def removed(self) -> bool:
        """The fastener has left its thread (it now spins freely in the socket)."""
        return False

    @property
    def axial_travel_m(self) -> float:
        """How far the fastener has backed out along its axis [m] (0 when seated)."""
        return 0.0


class FastenerState(StrEnum):
    HELD = "held"
    TURNING = "turning"
    OUT = "out"


@dataclass
class ThreadedFastener(FastenerLoad):
    """A threaded fastener (screw or nut) seated in the socket.

    breakaway_nm: torque to start loosening it [Nm]; running_nm: prevailing torque right after
    break-away (default 30 % of break-away) [Nm], falling linearly to 0 over the thread;
    thread_length_m / pitch_m: engaged thread and pitch [m] (turns to remove = length / pitch);
    seized: it never breaks away; play_rad: socket-on-hex backlash [rad]; stiffness_nm_rad and
    damping_nm_s_rad: the elastic engagement in series with it, lumped (extension, gearbox, clutch,
    joint); the default makes the wind-up to break-away take tens of milliseconds, so the rise on
    engagement stands apart from the motor's in-rush.
    """

    breakaway_nm: float = 25.0
    running_nm: float | None = None
    thread_length_m: float = 0.012
    pitch_m: float = 0.00125
    seized: bool = False
    play_rad: float = 0.3
    stiffness_nm_rad: float = 5.0
    damping_nm_s_rad: float = 0.2
    turned_rad: float = field(default=0.0, init=False)
    state: FastenerState = field(default=FastenerState.HELD, init=False)
    peak_torque_nm: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        for name in ("breakaway_nm", "thread_length_m", "pitch_m", "stiffness_nm_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValidationError(f"must be a positive number, got {v}", path=name)
        for name in ("play_rad", "damping_nm_s_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValidationError(f"must be >= 0, got {v}", path=name)
        if self.running_nm is None:
            self.running_nm = 0.3 * self.breakaway_nm
        if not 0 <= self.running_nm <= self.breakaway_nm:
            raise ValidationError(
                f"must be in [0, breakaway_nm = {self.breakaway_nm}], got {self.running_nm}",
                path="running_nm",
            )
        self._hold_nm = self.breakaway_nm
        self._lock = threading.Lock()

    @property
    def turns_to_remove(self) -> float:
        return self.thread_length_m / self.pitch_m

    @property
    def removed(self) -> bool:
        return self.state is FastenerState.OUT

    @property
    def axial_travel_m(self) -> float:
        return min(self.turned_rad / (2 * math.pi) * self.pitch_m, self.thread_length_m)

    def _running_now(self) -> float:
        progress = min(self.turned_rad / (2 * math.pi * self.turns_to_remove), 1.0)
        assert self.running_nm is not None
        return self.running_nm * (1.0 - progress)

    def _spring(self, socket_angle_rad: float, speed: float) -> float:
        rel = socket_angle_rad - self.turned_rad
        if rel > self.play_rad:
            e = rel - self.play_rad
        elif rel < -self.play_rad:
            e = rel + self.play_rad
        else:
            return 0.0
        tau = self.stiffness_nm_rad * e + self.damping_nm_s_rad * speed
        # the socket pushes on the flank it touches; damping cannot pull it off
        return max(tau, 0.0) if e > 0 else min(tau, 0.0)

    def torque_nm(self, socket_angle_rad: float, socket_speed_rad_s: float, dt_s: float) -> float:
        with self._lock:
            if self.state is FastenerState.OUT:
                return 0.0
            tau = self._spring(socket_angle_rad, socket_speed_rad_s)
            if self.state is FastenerState.HELD:
                if tau >= self._hold_nm and not self.seized:
                    self.state = FastenerState.TURNING
                else:
                    self.peak_torque_nm = max(self.peak_torque_nm, tau)
                    return tau
            # turning: the (massless) fastener follows so the engagement carries the running torque
            run = self._running_now()
            theta = socket_angle_rad - self.play_rad - run / self.stiffness_nm_rad
            if theta > self.turned_rad:
                self.turned_rad = theta
            else:  # the socket stopped pushing: friction holds it again at the running level
                self.state = FastenerState.HELD
                self._hold_nm = max(run, 1e-6)
            if self.turned_rad >= 2 * math.pi * self.turns_to_remove:
                self.turned_rad = 2 * math.pi * self.turns_to_remove
                self.state = FastenerState.OUT
                return 0.0
            if self.state is FastenerState.HELD:
                return self._spring(socket_angle_rad, 0.0)
            # the engagement carries exactly the running torque (no relative motion, no damping)
            return run
