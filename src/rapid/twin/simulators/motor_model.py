"""The nut-runner's motor, gearbox and current sensor as a small physical model.

A PWM-driven brushed DC motor seen at the socket (gearbox lumped in): the torque at duty `d` and
socket speed `u` (in the driven direction) follows the motor's straight torque-speed line
`tau = tau_stall * (d - u / omega_free)`, and the Hall sensor reads `I = tau / k_t` with
`k_t = tau_stall / I_stall`. Coulomb losses `tau_f = tau_stall * I_nl / I_stall` make the no-load
current `I_nl`. The rotor inertia (reflected to the socket) integrates the torque balance against
the pluggable `FastenerLoad`. What comes out is the profile the research used as evidence:
an in-rush at start, no-load spin, a rise on engagement, the break-away peak, the run-out over the
thread, free spin once the fastener is out, and the stall current when it is seized (or when the
motor jams).

Units: rad, rad/s, Nm, A, s. Angles are loosening-positive (counter-clockwise).
"""

from __future__ import annotations

import math
import random
import threading
from dataclasses import dataclass

from rapid.twin.simulators.fastener_load import FastenerLoad

__all__ = ["MotorParams", "NutRunnerModel"]

_DT = 5e-4


@dataclass(frozen=True)
class MotorParams:
    """The tool's datasheet-style figures at full duty, seen at the socket."""

    no_load_rpm: float = 800.0
    stall_torque_nm: float = 60.0
    stall_current_a: float = 45.0
    no_load_current_a: float = 1.2
    inertia_kg_m2: float = 0.01
    sensor_tau_s: float = 0.002
    sensor_noise_a: float = 0.05

    @property
    def k_t(self) -> float:
        return self.stall_torque_nm / self.stall_current_a

    @property
    def friction_nm(self) -> float:
        return self.stall_torque_nm * self.no_load_current_a / self.stall_current_a

    @property
    def omega_free(self) -> float:
        """Speed where the torque line crosses zero at full duty, so that the no-load speed (where
        it meets the losses) is `no_load_rpm` [rad/s]."""
        w0 = self.no_load_rpm * 2 * math.pi / 60.0
        return w0 / (1.0 - self.no_load_current_a / self.stall_current_a)


class NutRunnerModel:
    """The motor state, stepped by `advance(dt_s)`. Thread-safe; `engage()` at any time."""

    def __init__(self, params: MotorParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else MotorParams()
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self.duty = 0.0
        self.sign = 1.0  # +1 loosening (CCW), -1 tightening (CW)
        self.powered = False
        self.jammed = False
        self.omega = 0.0  # socket speed, loosening positive [rad/s]
        self.angle = 0.0  # socket angle since engagement [rad]
        self.current_a = 0.0  # true current [A]
        self.measured_a = 0.0  # filtered sensor reading before noise [A]
        self.load: FastenerLoad | None = None

    # ---- inputs --------------------------------------------------------------------------------
    def drive(self, powered: bool, duty: float, loosen: bool) -> None:
        with self._lock:
            self.powered = bool(powered)
            self.duty = float(duty)
            self.sign = 1.0 if loosen else -1.0

    def engage(self, load: FastenerLoad | None) -> None:
        """Seat the socket on `load` (None: nothing, it spins freely). Resets the socket angle."""
        with self._lock:
            self.load = load
            self.angle = 0.0

    def disengage(self) -> None:
        self.engage(None)

    @property
    def rpm(self) -> float:
        return self.omega * 60.0 / (2 * math.pi)

    # ---- integration ---------------------------------------------------------------------------
    def advance(self, dt_s: float) -> None:
        with self._lock:
            n = max(1, math.ceil(dt_s / _DT))
            h = dt_s / n
            for _ in range(n):
                self._step(h)

    def _step(self, h: float) -> None:
        p = self.params
        load = self.load
        if not self.powered and self.omega == 0.0 and load is None:
            self.current_a = 0.0
            self.measured_a += (0.0 - self.measured_a) * min(1.0, h / p.sensor_tau_s)
            return
        driving = self.powered and self.duty > 0.0
        if driving:
            u = self.sign * self.omega  # speed in the driven direction
            tau_m = p.stall_torque_nm * (self.duty - u / p.omega_free)
            tau_m = max(tau_m, 0.0)  # the driver does not brake regeneratively
            tau_drive = self.sign * tau_m
        else:
            tau_m = 0.0
            tau_drive = 0.0
        tau_load = load.torque_nm(self.angle, self.omega, h) if load is not None else 0.0
        net = tau_drive - tau_load
        if self.jammed:
            self.omega = 0.0
        elif self.omega == 0.0 and abs(net) <= p.friction_nm:
            pass  # static friction holds the rotor
        else:
            fric = p.friction_nm * (
                math.copysign(1.0, self.omega) if self.omega else math.copysign(1.0, net)
            )
            new = self.omega + (net - fric) * h / p.inertia_kg_m2
            if self.omega != 0.0 and new * self.omega < 0 and abs(net) <= p.friction_nm:
                new = 0.0  # friction stops it; it does not reverse
            self.omega = new
        self.angle += self.omega * h
        if driving:
            # recompute with the updated speed (the stalled case keeps u = 0)
            u = self.sign * self.omega
            tau_m = max(p.stall_torque_nm * (self.duty - u / p.omega_free), 0.0)
        self.current_a = tau_m / p.k_t
        self.measured_a += (self.current_a - self.measured_a) * min(1.0, h / p.sensor_tau_s)

    def sample_a(self) -> float:
        """One sensor reading: filtered current plus noise [A] (>= 0)."""
        with self._lock:
            noise = (
                self._rng.gauss(0.0, self.params.sensor_noise_a)
                if self.params.sensor_noise_a
                else 0.0
            )
            return max(self.measured_a + noise, 0.0)
