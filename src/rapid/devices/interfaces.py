"""Abstract device interfaces: `Device`, `Gantry`, `NutRunner`, `Arm`, `Camera`.

Every device is used the same way (LeRobot style)::

    with SocketGantry(spec) as gantry:     # connect() on entry
        gantry.move_to(1.2)                # validated against the spec, then moved
    # leaving the block stops any motion and disconnects, also on an exception

Implementations (real drivers in `rapid.devices`, twin devices in `rapid.twin`) subclass these and
fill in the `_`-prefixed hooks. The public methods here do the checks every implementation must
share: connected or `DeviceNotConnectedError`; targets inside the spec (gantry travel, joint limits,
speed limits, workspace envelope) or `WorkspaceViolation` (refused, never clamped); then the hook.

Frames follow `rapid.cell.spec`; units are SI (m, rad, s, N, A). Joint vectors are
`q = [gantry_m, j1..j6]` (the gantry is joint 0 everywhere).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar, Self

import numpy as np

from rapid.cell.spec import CameraIntrinsics, CellSpec
from rapid.devices import limits
from rapid.errors import DeviceError, DeviceNotConnectedError, ValidationError, WorkspaceViolation

__all__ = [
    "Device",
    "Gantry",
    "GantryStatus",
    "NutRunner",
    "NutRunnerStatus",
    "Direction",
    "CurrentBuffer",
    "CurrentTrace",
    "Arm",
    "JointTrajectory",
    "Camera",
    "RGBDFrame",
    "FORCE_MODE_SPEED_M_S",
]

FORCE_MODE_SPEED_M_S = 0.05
"""Force mode's speed cap along the push (its compliant axis) [m/s]: with nothing in the way the
10 N push drives the TCP at this speed until the socket meets something. The UR driver commands it
(`ur16e.FORCE_MODE_LIMITS`) and the twin's arm descends at it, so both take the same time."""


# ---------------------------------------------------------------------------------------------
# Device
# ---------------------------------------------------------------------------------------------
class Device(ABC):
    """A connectable device bound to a `CellSpec`.

    Subclasses implement `_connect()` and `_disconnect()`; moving devices also `_stop()`.
    `connect()` returns the device so `with Driver(spec).connect() as d:` and `with Driver(spec) as d:`
    both work. Leaving a `with` block stops motion (errors while stopping are swallowed so the
    disconnect still happens) and disconnects.
    """

    name: str = "device"

    def __init__(self, spec: CellSpec | None = None) -> None:
        self.spec: CellSpec = spec if spec is not None else CellSpec.default()
        self._connected = False

    # ---- lifecycle -----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> Self:
        """Open the connection (idempotent). Raises `DeviceError` subclasses on failure."""
        if not self.is_connected:
            self._connect()
            self._connected = True
        return self

    def disconnect(self) -> None:
        """Close the connection (idempotent). A moving device is stopped first by its driver."""
        if not self._connected:
            return
        try:
            self._disconnect()
        finally:
            self._connected = False

    def stop(self) -> None:
        """Stop all motion now. Devices that do not move do nothing."""
        self._require_connected()
        self._stop()

    def __enter__(self) -> Self:
        return self.connect()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self.is_connected:
                self._stop()
        except DeviceError:
            pass
        finally:
            self.disconnect()

    # ---- hooks ---------------------------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    def _stop(self) -> None:  # noqa: B027 - deliberately empty default for non-moving devices
        """Stop motion (default: nothing moves)."""

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self.name} is not connected; call connect() first")

    def __repr__(self) -> str:
        state = "connected" if self.is_connected else "disconnected"
        return f"<{type(self).__name__} {self.name} {state}>"


# ---------------------------------------------------------------------------------------------
# Gantry
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GantryStatus:
    """The gantry's state as its controller reports it.

    position_m: absolute encoder position [m]; target_m: the commanded target [m] (None when idle
    since power-up); velocity_m_s: signed carriage speed [m/s]; moving: a move is in progress;
    homed: the axis has been homed since power-up; fault: a fault code (e.g. `"ENCODER"`, `"STALL"`,
    `"LIMIT"`), None when healthy.
    """

    position_m: float
    target_m: float | None = None
    velocity_m_s: float = 0.0
    moving: bool = False
    homed: bool = True
    fault: str | None = None


class Gantry(Device):
    """The linear axis (joint 0). Positions in [0, spec.gantry.travel_m] m."""

    name = "gantry"

    def move_to(self, position_m: float, speed_m_s: float | None = None, wait: bool = True) -> None:
        """Move to an absolute position [m] at `speed_m_s` (None: the spec's maximum after the
        safety scale). `wait=True` blocks until the move ends (raising `DeviceFault` if it ended in
        a fault); `wait=False` returns once the controller accepted it. Out-of-travel targets and
        speeds above the limit raise `WorkspaceViolation` and nothing moves."""
        self._require_connected()
        p = limits.check_gantry_position(self.spec, position_m)
        v = limits.check_gantry_speed(self.spec, speed_m_s)
        self._move_to(p, v, wait)

    @property
    def position_m(self) -> float:
        """The encoder position [m]."""
        return self.status().position_m

    def status(self) -> GantryStatus:
        self._require_connected()
        return self._status()

    def home(self, wait: bool = True) -> None:
        """Run the homing move (to 0 m) and mark the axis homed."""
        self._require_connected()
        self._home(wait)

    def wait_until_idle(self, timeout_s: float | None = None) -> GantryStatus:
        """Block until no move is in progress; raises `DeviceFault` on a fault and
        `DeviceTimeoutError` after `timeout_s` (default: long enough for a full-travel move)."""
        self._require_connected()
        return self._wait_until_idle(timeout_s)

    @abstractmethod
    def _move_to(self, position_m: float, speed_m_s: float, wait: bool) -> None: ...

    @abstractmethod
    def _status(self) -> GantryStatus: ...

    @abstractmethod
    def _home(self, wait: bool) -> None: ...

    @abstractmethod
    def _stop(self) -> None: ...

    @abstractmethod
    def _wait_until_idle(self, timeout_s: float | None) -> GantryStatus: ...


# ---------------------------------------------------------------------------------------------
# Nut-runner
# ---------------------------------------------------------------------------------------------
class Direction(StrEnum):
    """Spindle direction seen from the tool looking at the fastener. Right-hand threads loosen
    counter-clockwise."""

    CW = "cw"
    CCW = "ccw"

    @classmethod
    def loosen(cls) -> Direction:
        return cls.CCW

    @classmethod
    def tighten(cls) -> Direction:
        return cls.CW


@dataclass(frozen=True)
class NutRunnerStatus:
    """The tool board's state. duty in [0, 1]; current_a the latest motor current [A]; fault a
    code (`"STALL"`, `"WATCHDOG"`, `"OVERCURRENT"`), None when healthy."""

    enabled: bool
    running: bool
    direction: Direction
    duty: float
    current_a: float
    fault: str | None = None


@dataclass(frozen=True)
class CurrentTrace:
    """Motor-current samples: `t_s` (N,) on the host's `time.monotonic()` clock [s], `current_a`
    (N,) [A], and `seq` (N,) the board's sample counter (gaps show lost datagrams)."""

    t_s: np.ndarray
    current_a: np.ndarray
    seq: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)


class CurrentBuffer:
    """A thread-safe ring buffer of (t_s, current_a, seq) samples, newest last."""

    def __init__(self, maxlen: int = 200_000) -> None:
        self._lock = threading.Lock()
        self._data: deque[tuple[float, float, int]] = deque(maxlen=maxlen)

    def append(self, t_s: float, current_a: float, seq: int = 0) -> None:
        with self._lock:
            self._data.append((t_s, current_a, seq))

    def extend(self, samples: list[tuple[float, float, int]]) -> None:
        with self._lock:
            self._data.extend(samples)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def snapshot(self, since_s: float | None = None) -> CurrentTrace:
        """The samples with `t_s >= since_s` (all when None)."""
        with self._lock:
            rows = list(self._data)
        if since_s is not None:
            rows = [r for r in rows if r[0] >= since_s]
        if not rows:
            return CurrentTrace(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))
        a = np.asarray(rows, dtype=float)
        return CurrentTrace(a[:, 0].copy(), a[:, 1].copy(), a[:, 2].astype(np.int64))


class NutRunner(Device):
    """The Ethernet nut-runner. Speed as a PWM duty in [0, 1] or an rpm in (0, tool.max_rpm]
    (rpm maps linearly to duty: duty = rpm / max_rpm at no load).

    Declared capability (a class attribute; missing: `DeviceError` naming it):
    `supports_reset`: `reset()` clears a latched board fault (`STALL`, `WATCHDOG`) so the next
    `run()` is accepted (hook `_reset`).
    """

    name = "nut-runner"
    supports_reset: ClassVar[bool] = False

    def run(
        self,
        direction: Direction | str,
        duty: float | None = None,
        rpm: float | None = None,
    ) -> None:
        """Enable the motor and spin it in `direction` at `duty` or `rpm` (exactly one)."""
        self._require_connected()
        try:
            direction = Direction(direction)
        except ValueError:
            raise ValidationError(
                f"direction must be 'cw' or 'ccw', got {direction!r}", path="direction"
            ) from None
        if (duty is None) == (rpm is None):
            raise ValidationError("give exactly one of duty or rpm", path="duty")
        if rpm is not None:
            d = limits.check_rpm(self.spec, rpm) / self.spec.tool.max_rpm
        else:
            d = limits.check_duty(duty)
        self._run(direction, d)

    def status(self) -> NutRunnerStatus:
        self._require_connected()
        return self._status()

    def current(self, since_s: float | None = None) -> CurrentTrace:
        """Motor-current samples received so far (optionally only those at or after `since_s`,
        host `time.monotonic()` seconds)."""
        self._require_connected()
        return self._current_buffer().snapshot(since_s)

    def clear_current(self) -> None:
        """Forget the buffered current samples."""
        self._current_buffer().clear()

    def reset(self) -> None:
        """Clear a latched fault (`status().fault` becomes None); the motor stays off. Raises
        `DeviceError` when this nut-runner does not declare `supports_reset`."""
        self._require_connected()
        self._reset()

    def _reset(self) -> None:
        raise DeviceError(
            f"{type(self).__name__} does not support the capability 'reset' (clearing a latched "
            "fault); clear it on the tool board, or use a driver with supports_reset = True"
        )

    @abstractmethod
    def _run(self, direction: Direction, duty: float) -> None: ...

    @abstractmethod
    def _status(self) -> NutRunnerStatus: ...

    @abstractmethod
    def _stop(self) -> None: ...

    @abstractmethod
    def _current_buffer(self) -> CurrentBuffer: ...


# ---------------------------------------------------------------------------------------------
# Arm
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointTrajectory:
    """A time-parameterised joint path: `t_s` (N,) strictly increasing [s] from 0 and `q` (N, 7)
    [m, rad] (gantry first). Validated on construction (shapes, finiteness, monotone time)."""

    t_s: np.ndarray
    q: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        q = np.asarray(self.q, dtype=float)
        if t.ndim != 1 or len(t) < 1:
            raise ValidationError(f"needs shape (N,), N >= 1, got {t.shape}", path="t_s")
        if q.shape != (len(t), 7):
            raise ValidationError(f"needs shape ({len(t)}, 7), got {q.shape}", path="q")
        if not np.all(np.isfinite(t)):
            raise ValidationError("contains NaN or inf", path="t_s")
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            i = int(np.argwhere(np.diff(t) <= 0)[0, 0]) + 1
            raise ValidationError(f"times must strictly increase (t[{i}] = {t[i]})", path="t_s")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "q", q)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def __len__(self) -> int:
        return len(self.t_s)


class Arm(Device):
    """The arm on its gantry, driven in the 7-DoF joint space `q = [gantry_m, j1..j6]`.

    Required hooks: `_joint_positions`, `_move_to_joints`, `_execute_trajectory`, `_stop`.
    Every arm keeps its motion clock: `motion_time_s`, the time its motions took [s] (the twin:
    their nominal durations; a real arm: the time spent in its motion commands), which the skills
    add to the cell's clock around motions the arm times itself (the force-mode approach).

    Declared capabilities (class attributes; a call to a capability the arm does not declare
    raises `DeviceError` naming it, never a silent no-op):
    `supports_linear_moves`: `move_linear` (hook `_move_linear`);
    `supports_force_mode`: `start_force_mode` / `stop_force_mode` (hooks `_start_force_mode`,
    `_stop_force_mode`), which the force-mode unscrew routine (`rapid.skills.unscrew`) uses;
    `supports_lateral_compliance`: `comply_laterally` (hook `_comply_laterally`), force mode with
    the lateral axes compliant at 0 N, which records the servo reference.
    """

    name = "arm"
    supports_linear_moves: ClassVar[bool] = False
    supports_force_mode: ClassVar[bool] = False
    supports_lateral_compliance: ClassVar[bool] = False

    def __init__(self, spec: CellSpec | None = None) -> None:
        super().__init__(spec)
        self._motion_time_s = 0.0
        self._force_mode_on = False

    @property
    def motion_time_s(self) -> float:
        """The time the arm's motions took so far [s] (see the class docstring)."""
        return self._motion_time_s

    def _add_motion_time(self, seconds: float) -> None:
        """For implementations: account `seconds` of motion to `motion_time_s`."""
        self._motion_time_s += max(float(seconds), 0.0)

    @property
    def in_force_mode(self) -> bool:
        """Force mode is on (between `start_force_mode` and `stop_force_mode`)."""
        return self._force_mode_on

    def joint_positions(self) -> np.ndarray:
        """Measured q (7,) [m, rad]."""
        self._require_connected()
        return np.asarray(self._joint_positions(), dtype=float)

    def T_world_tcp(self) -> np.ndarray:
        """The TCP pose in `world` from the measured joints (forward kinematics of the spec)."""
        from rapid.kinematics.fk import fk_tcp

        return fk_tcp(self.spec, self.joint_positions())

    def move_to_joints(self, q: np.ndarray, speed_scale: float = 1.0) -> None:
        """Joint-space move to q (7,), at `speed_scale` in (0, 1] of the spec's speed limits.
        Blocks until done. Refuses targets outside the joint limits or with the TCP outside the
        workspace envelope (`WorkspaceViolation`)."""
        self._require_connected()
        q = limits.check_joints(self.spec, q)
        if not 0.0 < float(speed_scale) <= 1.0:
            raise WorkspaceViolation(f"speed_scale {speed_scale} is outside (0, 1]")
        self._move_to_joints(q, float(speed_scale))

    def execute_trajectory(self, trajectory: JointTrajectory) -> None:
        """Follow `trajectory` (blocking). Every sample must respect the joint limits, keep the TCP
        inside the envelope and move no joint faster than `spec.qd_max`; else `WorkspaceViolation`
        and nothing moves. The arm must start at the trajectory's first sample (within 1 mm / 1
        mrad) or `WorkspaceViolation` is raised."""
        self._require_connected()
        if not isinstance(trajectory, JointTrajectory):
            raise ValidationError("expected a JointTrajectory", path="trajectory")
        limits.check_trajectory(self.spec, trajectory.t_s, trajectory.q)
        q_now = self.joint_positions()
        gap = np.abs(q_now - trajectory.q[0])
        if np.any(gap > 1e-3):
            j = int(np.argmax(gap))
            raise WorkspaceViolation(
                f"trajectory starts {gap[j]:.4g} away from the current position on joint {j}; "
                "move to trajectory.q[0] first"
            )
        self._execute_trajectory(trajectory)

    def move_linear(self, T_world_tcp: np.ndarray, speed_m_s: float = 0.05) -> None:
        """Straight-line TCP move to `T_world_tcp` (arm only; the gantry stays) at `speed_m_s`
        (<= safety.max_tcp_speed_m_s). Blocks until done. Refuses targets outside the envelope."""
        self._require_connected()
        self._require_capability("linear_moves", self.supports_linear_moves)
        T = limits.check_tcp_target(self.spec, T_world_tcp)
        v = float(speed_m_s)
        if not 0.0 < v <= self.spec.safety.max_tcp_speed_m_s:
            raise WorkspaceViolation(
                f"TCP speed {v} m/s is outside (0, {self.spec.safety.max_tcp_speed_m_s}] m/s"
            )
        self._move_linear(T, v)

    def start_force_mode(self, force_n: float) -> None:
        """Push along the TCP's +z (the approach direction) with `force_n` [N], compliant along that
        axis and stiff in the others, until `stop_force_mode()`. force_n in (0, safety.max_force_n]."""
        self._require_connected()
        self._require_capability("force_mode", self.supports_force_mode)
        self._start_force_mode(limits.check_force(self.spec, force_n))
        self._force_mode_on = True

    def stop_force_mode(self) -> None:
        self._require_connected()
        self._require_capability("force_mode", self.supports_force_mode)
        try:
            self._stop_force_mode()
        finally:
            self._force_mode_on = False

    def comply_laterally(self) -> float:
        """In force mode: let the TCP follow the seated socket sideways (the TCP's x and y
        compliant at 0 N, the push along z kept) until it settles over the fastener's axis, then
        stiff in x and y again. Returns how far the TCP moved sideways [m] (0: nothing holds the
        socket). `DeviceError` when not in force mode or without `supports_lateral_compliance`."""
        self._require_connected()
        self._require_capability("lateral_compliance", self.supports_lateral_compliance)
        if not self.in_force_mode:
            raise DeviceError("comply_laterally needs force mode; call start_force_mode() first")
        return float(self._comply_laterally())

    def _require_capability(self, capability: str, declared: bool) -> None:
        if not declared:
            raise DeviceError(
                f"{type(self).__name__} does not support the capability '{capability}' "
                f"(supports_{capability} is False)"
            )

    # ---- hooks ---------------------------------------------------------------------------------
    @abstractmethod
    def _joint_positions(self) -> np.ndarray: ...

    @abstractmethod
    def _move_to_joints(self, q: np.ndarray, speed_scale: float) -> None: ...

    @abstractmethod
    def _execute_trajectory(self, trajectory: JointTrajectory) -> None: ...

    @abstractmethod
    def _stop(self) -> None: ...

    def _move_linear(self, T_world_tcp: np.ndarray, speed_m_s: float) -> None:
        self._require_capability("linear_moves", False)

    def _start_force_mode(self, force_n: float) -> None:
        self._require_capability("force_mode", False)

    def _stop_force_mode(self) -> None:
        self._require_capability("force_mode", False)

    def _comply_laterally(self) -> float:
        self._require_capability("lateral_compliance", False)
        return 0.0


# ---------------------------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RGBDFrame:
    """One aligned RGB-D capture.

    color: (H, W, 3) uint8 RGB; depth_m: (H, W) float32 metric depth along the optical axis,
    aligned to colour, 0 where there is no return; intrinsics: of the colour stream (H, W match);
    T_world_camera: 4x4 pose of the colour optical frame at capture time; timestamp_s: capture time
    on the host's `time.monotonic()` clock [s].
    """

    color: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    timestamp_s: float
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.color.shape != (h, w, 3) or self.color.dtype != np.uint8:
            raise ValidationError(
                f"needs ({h}, {w}, 3) uint8, got {self.color.shape} {self.color.dtype}",
                path="color",
            )
        if self.depth_m.shape != (h, w) or self.depth_m.dtype != np.float32:
            raise ValidationError(
                f"needs ({h}, {w}) float32, got {self.depth_m.shape} {self.depth_m.dtype}",
                path="depth_m",
            )
        T = np.asarray(self.T_world_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValidationError("needs a finite 4x4 transform", path="T_world_camera")
        object.__setattr__(self, "T_world_camera", T)


class Camera(Device):
    """An RGB-D camera; `capture()` returns one aligned `RGBDFrame`."""

    name = "camera"

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.spec.camera.intrinsics

    def capture(self) -> RGBDFrame:
        self._require_connected()
        return self._capture()

    @abstractmethod
    def _capture(self) -> RGBDFrame: ...
