"""The job's device guard: a device that fails mid-run stops every moving device and pauses the run.

    guard = DeviceGuard.install(cell)       # before the run (the main job does it)
    ...                                     # a driver error -> DeviceFaultStop

`install` puts a thin wrapper around the cell's arm, nut-runner and gantry (the gantry the arm
drives as joint 0 included). When a call into one of them raises a `DeviceError` (a timeout, a
dropped or malformed reply, a latched stall or encoder fault, a connection lost under a running
motor), the guard trips, once: it switches the nut-runner off, ends the arm's force mode and stops
the arm and the gantry (each reached even if another fails), and raises `DeviceFaultStop` naming
the device. From then on every motion command through the wrappers (`move_*`, `execute_trajectory`,
`start_force_mode`, `comply_laterally`, the nut-runner's `run`, the gantry's `move_to` / `home`)
raises the same `DeviceFaultStop` without reaching the device, so nothing moves again in this
process; a later job resumes the plan (`rapid run --resume`).

`DeviceFaultStop` is a `StopRequested`: the removal skills treat it as a stop (the part in progress
goes back to pending, nothing is retracted or retried) and the executor records the run `paused`
with the fault. A refusal (`WorkspaceViolation`: a target outside the envelope) is no device fault
and passes through unchanged. A device error while the operator stops the run (the stop halts the
devices, the motion in progress ends early) is no fault either: it is raised as `StopRequested`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rapid.errors import DeviceError, RapidError, WorkspaceViolation
from rapid.skills.control import StopRequested

__all__ = ["DeviceFaultStop", "DeviceGuard", "FaultRecord", "MOTION_METHODS"]

MOTION_METHODS = frozenset(
    {
        "move_to_joints",
        "execute_trajectory",
        "move_linear",
        "start_force_mode",
        "comply_laterally",
        "run",
        "move_to",
        "home",
    }
)
"""The calls that set a device in motion: refused once the guard has tripped."""

_HALT_METHODS = frozenset({"stop", "stop_force_mode", "disconnect"})
"""Calls that only bring a device to rest: always passed on, errors swallowed once tripped."""


@dataclass(frozen=True)
class FaultRecord:
    """The fault that tripped the guard: the device (its name and, for a socket device, its
    endpoint), what failed (the call and the driver's message) and the cell time [s]."""

    device: str
    endpoint: str | None
    call: str
    error: str
    message: str
    cell_time_s: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "device": self.device,
            "endpoint": self.endpoint,
            "call": self.call,
            "error": self.error,
            "message": self.message,
            "cell_time_s": round(self.cell_time_s, 3),
        }


class DeviceFaultStop(StopRequested):
    """A device failed during the run: the moving devices were stopped and the run pauses."""

    def __init__(self, fault: FaultRecord) -> None:
        super().__init__(fault.message)
        self.fault = fault


def _endpoint(device: Any) -> str | None:
    with contextlib.suppress(Exception):
        host, port = device.endpoint
        return f"{host}:{port}"
    return None


class _Guarded:
    """Delegates every attribute to `inner`; calls go through the guard (see the module)."""

    def __init__(self, inner: Any, guard: DeviceGuard, label: str) -> None:
        object.__setattr__(self, "inner", inner)
        object.__setattr__(self, "_guard", guard)
        object.__setattr__(self, "_label", label)

    def __getattr__(self, name: str) -> Any:
        if name == "inner" or name.startswith("__"):
            raise AttributeError(name)
        # a property may talk to the device too (the gantry's `position_m` asks for STATUS)
        value = self._guard._wrap_call(self, name, lambda: getattr(self.inner, name))()
        if name.startswith("_") or not callable(value):
            return value
        return self._guard._wrap_call(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.inner, name, value)

    def __repr__(self) -> str:
        return f"<guarded {self.inner!r}>"


class DeviceGuard:
    """Trips once on the first device fault of a cell (see the module docstring)."""

    def __init__(self, cell: Any, stopped: Callable[[], bool] | None = None) -> None:
        self.cell = cell
        self.stopped = stopped or (lambda: False)
        """True while the run is being stopped on purpose: a motion cut short by that stop is
        no device fault; its error reaches the caller as `StopRequested`."""
        self.fault: FaultRecord | None = None
        self.refused: list[str] = []
        """Motion calls refused after the trip (`device.call`), in order."""
        self.on_trip: list[Callable[[FaultRecord], None]] = []
        """Called once the devices are stopped, with the fault (errors swallowed)."""
        self._lock = threading.Lock()
        self._raw: list[Any] = []  # the wrapped devices, in halt order (once installed)

    @property
    def tripped(self) -> bool:
        return self.fault is not None

    @classmethod
    def install(cls, cell: Any, *, stopped: Callable[[], bool] | None = None) -> DeviceGuard:
        """Wrap `cell.nutrunner`, `cell.arm`, `cell.gantry` and the arm's own gantry in place;
        returns the guard (also kept in `cell.extras["device_guard"]`). `stopped()`: True once the
        run is stopped on purpose (the session's `control.stopped`)."""
        if isinstance(cell.extras.get("device_guard"), DeviceGuard):
            raise ValueError("this cell's devices are already guarded (install once)")
        guard = cls(cell, stopped)
        gantry = getattr(cell.arm, "gantry", None) or cell.gantry
        wrapped_gantry = guard._wrap(gantry, "gantry") if gantry is not None else None
        if gantry is not None and getattr(cell.arm, "gantry", None) is gantry:
            cell.arm.gantry = wrapped_gantry
        if cell.gantry is gantry:
            cell.gantry = wrapped_gantry
        elif cell.gantry is not None:
            cell.gantry = guard._wrap(cell.gantry, "gantry")
        if cell.nutrunner is not None:
            cell.nutrunner = guard._wrap(cell.nutrunner, "nut-runner")
        if cell.arm is not None:
            cell.arm = guard._wrap(cell.arm, "arm")
        # halt order: the tool first (a spinning socket), then the arm (its stop stops the gantry
        # it drives), then the gantry on its own
        order = {"nut-runner": 0, "arm": 1, "gantry": 2}
        guard._raw = [d for _, d in sorted(guard._raw, key=lambda rd: order[rd[0]])]
        cell.extras["device_guard"] = guard
        return guard

    def _wrap(self, device: Any, role: str) -> _Guarded:
        self._raw.append((role, device))
        return _Guarded(device, self, str(getattr(device, "name", role)))

    # ---- the trip -----------------------------------------------------------------------------
    def _wrap_call(self, proxy: _Guarded, name: str, fn):
        def call(*args, **kwargs):
            if self.fault is not None:
                if name in MOTION_METHODS:
                    self.refused.append(f"{proxy._label}.{name}")
                    raise DeviceFaultStop(self.fault)
                if name in _HALT_METHODS:
                    with contextlib.suppress(Exception):
                        return fn(*args, **kwargs)
                    return None
            try:
                return fn(*args, **kwargs)
            except DeviceFaultStop:
                raise
            except WorkspaceViolation:
                raise  # a refusal: nothing moved, no fault
            except DeviceError as exc:
                if self.fault is None and self.stopped():
                    # the operator's stop cut the motion short: no device fault, and a stop to
                    # whoever called (an error here would end the job as failed, not stopped)
                    raise StopRequested(f"the run was stopped ({exc})") from exc
                raise DeviceFaultStop(self.trip(proxy, name, exc)) from exc
            except RapidError:
                if self.fault is not None:  # a later error of a device after the trip
                    raise DeviceFaultStop(self.fault) from None
                raise

        return call

    def trip(self, proxy: _Guarded, call: str, exc: BaseException) -> FaultRecord:
        """Record the fault (the first one only), stop the moving devices, return the record."""
        with self._lock:
            if self.fault is not None:
                return self.fault
            inner = proxy.inner
            endpoint = _endpoint(inner)
            where = f" at {endpoint}" if endpoint else ""
            text = str(exc).strip() or type(exc).__name__
            message = (
                f"{proxy._label}{where} failed during {call}: {text}. The moving devices were "
                "stopped and the run is paused"
            )
            self.fault = FaultRecord(
                device=proxy._label,
                endpoint=endpoint,
                call=call,
                error=type(exc).__name__,
                message=message,
                cell_time_s=float(self.cell.clock.now()),
            )
        self.halt()
        for fn in self.on_trip:
            with contextlib.suppress(Exception):
                fn(self.fault)
        return self.fault

    def halt(self) -> None:
        """Motor off, force mode ended, arm and gantry stopped (every device reached)."""
        for device in self._raw:
            if not getattr(device, "is_connected", False):
                continue
            if getattr(device, "in_force_mode", False):
                with contextlib.suppress(Exception):
                    device.stop_force_mode()
            with contextlib.suppress(Exception):
                device.stop()
