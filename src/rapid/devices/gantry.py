"""`SocketGantry`: the driver for the linear axis's controller over TCP (docs/protocols/gantry.md).

The same driver talks to the real controller and to the simulator (`rapid sim up`); positions are
metres in the API and millimetres on the wire. Halt on silence: the driver sets the controller's
watchdog (`WATCHDOG <ms>`) and, while a move it commanded runs, a heartbeat thread sends `PING`
every quarter of it, so the axis brakes when this process dies or hangs. `clock` is what the
driver waits on (the host's monotonic clock; a simulated cell passes its own).
"""

from __future__ import annotations

import contextlib
import math
import threading

from rapid.cell.spec import CellSpec, Endpoint
from rapid.devices.host_clock import MONOTONIC, HostClock
from rapid.devices.interfaces import Gantry, GantryStatus
from rapid.devices.line_client import LineClient, Reply
from rapid.errors import (
    DeviceError,
    DeviceFault,
    DeviceTimeoutError,
    ProtocolError,
    ValidationError,
)

__all__ = ["SocketGantry", "trapezoid_time_s"]

_POLL_S = 0.02
_SETTLE_POLL_S = 0.005
"""Polling period once a move's planned time is over (it ends within a few ms)."""


def trapezoid_time_s(distance_m: float, v_m_s: float, a_m_s2: float) -> float:
    """Duration of a rest-to-rest trapezoidal move [s]."""
    d = abs(distance_m)
    if d <= v_m_s * v_m_s / a_m_s2:
        return 2.0 * math.sqrt(d / a_m_s2)
    return d / v_m_s + v_m_s / a_m_s2


def _num(fields: dict[str, str], key: str, what: str) -> float:
    try:
        value = float(fields[key])
    except KeyError:
        raise ProtocolError(f"gantry {what} reply lacks {key}=") from None
    except ValueError:
        raise ProtocolError(f"gantry {what} reply: {key}={fields[key]!r} is not a number") from None
    if not math.isfinite(value):
        raise ProtocolError(f"gantry {what} reply: {key}={fields[key]!r} is not finite")
    return value


def _flag(fields: dict[str, str], key: str) -> bool:
    value = fields.get(key)
    if value not in ("0", "1"):
        raise ProtocolError(f"gantry STATUS reply: {key}={value!r} (expected 0 or 1)")
    return value == "1"


class SocketGantry(Gantry):
    """The gantry controller at `endpoint` (default `spec.devices.gantry`).

    watchdog_s: the controller's host-silence timeout [s] (it brakes and latches `WATCHDOG` when a
    move this driver commanded gets no line for that long). heartbeat: run the thread that keeps it
    fed while a move runs (off: the owner calls `heartbeat()`, as a simulated cell does on its own
    clock, or a test that plays a dead controller). clock: what waits and timeouts run on.
    """

    def __init__(
        self,
        spec: CellSpec | None = None,
        endpoint: Endpoint | None = None,
        *,
        watchdog_s: float = 0.25,
        heartbeat: bool = True,
        clock: HostClock = MONOTONIC,
    ) -> None:
        super().__init__(spec)
        ep = endpoint if endpoint is not None else self.spec.devices.gantry
        if not 0.05 <= watchdog_s <= 10.0:
            raise ValidationError(f"must be in [0.05, 10] s, got {watchdog_s}", path="watchdog_s")
        self.watchdog_s = watchdog_s
        self.heartbeat_thread = heartbeat
        self.clock = clock
        self._client = LineClient(
            "gantry", ep.host, ep.port, self.spec.devices.timeout_s, on_open=self._on_open
        )
        self._moving = False  # a move this driver commanded may be running
        self._expected_end: float | None = None  # clock time its planned profile ends
        self._target_m: float | None = None
        """Where the move this driver commanded goes (None: none, or this driver stopped it):
        `wait_until_idle` checks the carriage got there."""
        self._halt = threading.Event()
        self._heart: threading.Thread | None = None

    @property
    def endpoint(self) -> tuple[str, int]:
        return self._client.host, self._client.port

    # ---- lifecycle -----------------------------------------------------------------------------
    def _connect(self) -> None:
        self._client.open()
        self._halt.clear()
        if self.heartbeat_thread:
            self._heart = threading.Thread(target=self._beat, name="gantry-heartbeat", daemon=True)
            self._heart.start()

    def _on_open(self) -> None:
        """On every (re)connection: check the controller answers and agrees with the spec, and set
        its watchdog."""
        self._client.request("PING", retry=False)
        self._check_limits(self._client.request("LIMITS", retry=False))
        self._client.request(f"WATCHDOG {int(round(self.watchdog_s * 1000))}", retry=False)

    def heartbeat(self) -> None:
        """Feed the controller's watchdog if a move this driver commanded may be running."""
        if not self._moving:
            return  # nothing to keep alive (checked before the lock: the idle thread never waits)
        with self._client._lock:
            if not self._moving or not self._client.is_open:
                return  # the next call reconnects; the axis braked
            with contextlib.suppress(DeviceError):
                self._client.request("PING", retry=False)

    def _beat(self) -> None:
        while not self._halt.wait(self.watchdog_s / 4.0):
            self.heartbeat()

    def _check_limits(self, reply: Reply) -> None:
        f = reply.fields
        travel_m = _num(f, "travel", "LIMITS") / 1000.0
        vmax = _num(f, "vmax", "LIMITS") / 1000.0
        g = self.spec.gantry
        if abs(travel_m - g.travel_m) > 1e-3:
            raise DeviceError(
                f"the gantry controller's travel is {travel_m:.3f} m but the cell spec says "
                f"{g.travel_m:.3f} m (gantry.travel_m); fix cell.toml or the controller"
            )
        if vmax + 1e-9 < g.max_speed_m_s * self.spec.safety.speed_scale:
            raise DeviceError(
                f"the gantry controller's speed limit {vmax:.3f} m/s is below the spec's "
                f"{g.max_speed_m_s:.3f} m/s (gantry.max_speed_m_s); fix cell.toml"
            )

    def _disconnect(self) -> None:
        self._halt.set()
        try:
            if self._client.is_open:
                self._client.request("STOP", retry=False)
        except DeviceError:
            pass
        finally:
            self._moving = False
            self._client.close()
            if self._heart is not None:
                self._heart.join(timeout=1.0)
                self._heart = None

    # ---- commands ------------------------------------------------------------------------------
    def _move_to(self, position_m: float, speed_m_s: float, wait: bool) -> None:
        start = self._status()
        if start.fault:
            raise DeviceFault(f"gantry fault {start.fault}; call reset() to clear it")
        t = trapezoid_time_s(
            position_m - start.position_m, speed_m_s, self.spec.gantry.max_accel_m_s2
        )
        self._moving = True
        self._target_m = position_m
        self._client.request(f"MOVE {position_m * 1000.0:.3f} {speed_m_s * 1000.0:.3f}")
        self._expected_end = self.clock.now() + t
        if wait:
            self._wait(t + self.spec.devices.timeout_s, target_m=position_m)

    def _home(self, wait: bool) -> None:
        start = self._status()
        v = self.spec.gantry.max_speed_m_s * self.spec.safety.speed_scale
        t = trapezoid_time_s(start.position_m, v, self.spec.gantry.max_accel_m_s2)
        self._moving = True
        self._target_m = 0.0
        self._client.request("HOME")
        self._expected_end = self.clock.now() + t
        if wait:
            self._wait(t + self.spec.devices.timeout_s, target_m=0.0)

    def _stop(self) -> None:
        self._target_m = None  # stopped on purpose: short of the target is no surprise
        self._client.request("STOP")

    def reset(self) -> None:
        """Clear a latched controller fault (the cause must be gone)."""
        self._require_connected()
        self._client.request("RESET")

    def _status(self) -> GantryStatus:
        reply = self._client.request("STATUS")
        f = reply.fields
        target = f.get("target")
        fault = f.get("fault")
        if fault is None or not fault.isalnum():
            raise ProtocolError(f"gantry STATUS reply: fault={fault!r}")
        if f.get("moving") == "0":
            self._moving = False
        return GantryStatus(
            position_m=_num(f, "pos", "STATUS") / 1000.0,
            target_m=None if target == "-" else _num(f, "target", "STATUS") / 1000.0,
            velocity_m_s=_num(f, "vel", "STATUS") / 1000.0,
            moving=_flag(f, "moving"),
            homed=_flag(f, "homed"),
            fault=None if fault == "NONE" else fault,
        )

    def _wait_until_idle(self, timeout_s: float | None) -> GantryStatus:
        if timeout_s is None:
            g = self.spec.gantry
            timeout_s = (
                trapezoid_time_s(
                    g.travel_m, g.max_speed_m_s * self.spec.safety.speed_scale, g.max_accel_m_s2
                )
                + self.spec.devices.timeout_s
            )
        # the move this driver commanded must have arrived: a controller that stopped it on its
        # own (its connection closed mid-move, a watchdog) leaves the carriage short
        return self._wait(timeout_s, target_m=self._target_m)

    def _wait(self, timeout_s: float, target_m: float | None) -> GantryStatus:
        clock = self.clock
        deadline = clock.now() + timeout_s
        while True:
            status = self._status()
            if status.fault:
                raise DeviceFault(
                    f"gantry fault {status.fault} at {status.position_m:.3f} m"
                    + (f" while moving to {target_m:.3f} m" if target_m is not None else "")
                    + "; the axis stopped; call reset() once the cause is fixed"
                )
            if not status.moving:
                tol = self.spec.gantry.encoder_resolution_m + 1e-9
                self._target_m = None  # the move is over, whichever way it ended
                if target_m is not None and abs(status.position_m - target_m) > tol:
                    raise DeviceError(
                        f"gantry stopped at {status.position_m:.3f} m before reaching "
                        f"{target_m:.3f} m (the controller stopped it: a lost connection, its watchdog "
                        "or another command)"
                    )
                return status
            now = clock.now()
            if now >= deadline:
                with contextlib.suppress(DeviceError):
                    self._client.request("STOP")
                raise DeviceTimeoutError(
                    f"gantry move did not finish within {timeout_s:.2f} s (at "
                    f"{status.position_m:.3f} m); stopped it"
                )
            # poll at _POLL_S during the profile (faults show within it), land the first poll on
            # its planned end and poll faster while it settles
            end = self._expected_end
            if end is not None and now < end - 1e-9:
                clock.sleep(min(_POLL_S, end - now))
            else:
                clock.sleep(_SETTLE_POLL_S)
