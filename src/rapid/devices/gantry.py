"""`SocketGantry`: the driver for the linear axis's controller over TCP (docs/protocols/gantry.md).

The same driver talks to the real controller and to the simulator (`rapid sim up`); positions are
metres in the API and millimetres on the wire.
"""

from __future__ import annotations

import contextlib
import math
import time

from rapid.cell.spec import CellSpec, Endpoint
from rapid.devices.interfaces import Gantry, GantryStatus
from rapid.devices.line_client import LineClient, Reply
from rapid.errors import DeviceError, DeviceFault, DeviceTimeoutError, ProtocolError

__all__ = ["SocketGantry", "trapezoid_time_s"]

_POLL_S = 0.02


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
    """The gantry controller at `endpoint` (default `spec.devices.gantry`)."""

    def __init__(self, spec: CellSpec | None = None, endpoint: Endpoint | None = None) -> None:
        super().__init__(spec)
        ep = endpoint if endpoint is not None else self.spec.devices.gantry
        self._client = LineClient(
            "gantry", ep.host, ep.port, self.spec.devices.timeout_s, on_open=self._on_open
        )

    @property
    def endpoint(self) -> tuple[str, int]:
        return self._client.host, self._client.port

    # ---- lifecycle -----------------------------------------------------------------------------
    def _connect(self) -> None:
        self._client.open()

    def _on_open(self) -> None:
        """On every (re)connection: check the controller answers and agrees with the spec."""
        self._client.request("PING", retry=False)
        self._check_limits(self._client.request("LIMITS", retry=False))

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
        try:
            if self._client.is_open:
                self._client.request("STOP", retry=False)
        except DeviceError:
            pass
        finally:
            self._client.close()

    # ---- commands ------------------------------------------------------------------------------
    def _move_to(self, position_m: float, speed_m_s: float, wait: bool) -> None:
        start = self._status()
        if start.fault:
            raise DeviceFault(f"gantry fault {start.fault}; call reset() to clear it")
        self._client.request(f"MOVE {position_m * 1000.0:.3f} {speed_m_s * 1000.0:.3f}")
        if wait:
            t = trapezoid_time_s(
                position_m - start.position_m, speed_m_s, self.spec.gantry.max_accel_m_s2
            )
            self._wait(t + self.spec.devices.timeout_s, target_m=position_m)

    def _home(self, wait: bool) -> None:
        start = self._status()
        self._client.request("HOME")
        if wait:
            v = self.spec.gantry.max_speed_m_s * self.spec.safety.speed_scale
            t = trapezoid_time_s(start.position_m, v, self.spec.gantry.max_accel_m_s2)
            self._wait(t + self.spec.devices.timeout_s, target_m=0.0)

    def _stop(self) -> None:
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
        return self._wait(timeout_s, target_m=None)

    def _wait(self, timeout_s: float, target_m: float | None) -> GantryStatus:
        deadline = time.monotonic() + timeout_s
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
                if target_m is not None and abs(status.position_m - target_m) > tol:
                    raise DeviceError(
                        f"gantry stopped at {status.position_m:.3f} m before reaching "
                        f"{target_m:.3f} m (stopped by another command?)"
                    )
                return status
            if time.monotonic() >= deadline:
                with contextlib.suppress(DeviceError):
                    self._client.request("STOP")
                raise DeviceTimeoutError(
                    f"gantry move did not finish within {timeout_s:.2f} s (at "
                    f"{status.position_m:.3f} m); stopped it"
                )
            time.sleep(_POLL_S)
