"""`UR16eArm`: the real UR16e through `ur_rtde` (the `hardware` extra), on the gantry.

The arm's six joints go through RTDE (`RTDEControlInterface` / `RTDEReceiveInterface`); joint 0
(the gantry) through a `Gantry` driver, so `q = [gantry_m, j1..j6]` as everywhere else. The real
gantry is commanded point to point, so a trajectory may move the gantry or the arm in a segment,
not both (`execute_trajectory` refuses a segment that moves both).

Frames: the controller's `base` frame is the DH base frame `ur_base` (ROS's `base_link` differs by
pi about z); the controller's TCP is set to `spec.T_tool0_tcp()` at connect, so poses sent with
`moveL` and read with `getActualTCPPose` are `T_urbase_tcp` as `[x, y, z, rx, ry, rz]` (m, axis-angle
rad). Force mode pushes along the TCP's z (the approach direction); `comply_laterally` makes the
TCP's x and y compliant at 0 N as well (forceMode's selection vector `[1, 1, 1, 0, 0, 0]`), waits
until the TCP stops moving sideways, and goes back to z only. `motion_time_s` is the wall time spent
in the blocking motion commands (moveJ, moveL, the servoJ stream, gantry moves, lateral settling).

`ur_rtde` is imported only in `connect()`; tests pass `rtde_factory` with a test double.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rapid.cell.spec import CellSpec
from rapid.devices.interfaces import FORCE_MODE_SPEED_M_S, Arm, Gantry, JointTrajectory
from rapid.errors import DeviceError, DeviceFault
from rapid.geometry import invert

__all__ = ["UR16eArm", "pose_to_T", "T_to_pose", "FORCE_MODE_LIMITS", "RtdeFactory"]

RtdeFactory = Callable[[str, float], tuple[Any, Any]]
"""`(host, frequency_hz) -> (RTDEControlInterface, RTDEReceiveInterface)`."""

FORCE_MODE_LIMITS = (0.005, 0.005, FORCE_MODE_SPEED_M_S, 0.05, 0.05, 0.05)
"""forceMode limits: along the compliant z axis the TCP speed cap [m/s]; on the stiff axes the
largest deviation allowed from the programmed pose [m, rad] (small: the socket's play and the
extension's compliance do the searching)."""
LATERAL_COMPLIANCE_LIMITS = (0.01, 0.01, 0.05, 0.05, 0.05, 0.05)
"""forceMode limits while x, y and z are compliant: speed caps on the three [m/s], deviations on the
rotations [rad]."""
LATERAL_SETTLE_M = 2e-5
"""`comply_laterally` ends when the TCP moved less than this sideways over `_SETTLE_POLLS` polls [m]."""
LATERAL_TIMEOUT_S = 1.0
_FORCE_MODE_TYPE = 2  # the force frame is the task frame, not transformed
_SELECTION = (0, 0, 1, 0, 0, 0)
_SELECTION_LATERAL = (1, 1, 1, 0, 0, 0)
_SETTLE_POLL_S = 0.01
_SETTLE_POLLS = 5
_LINEAR_ACCEL = 1.2  # URScript's movel default [m/s^2]
_SERVO_LOOKAHEAD_S = 0.1
_SERVO_GAIN = 300


def T_to_pose(T: np.ndarray) -> list[float]:
    """4x4 -> UR pose `[x, y, z, rx, ry, rz]` (m, axis-angle rad)."""
    return [*map(float, T[:3, 3]), *map(float, Rotation.from_matrix(T[:3, :3]).as_rotvec())]


def pose_to_T(pose: Sequence[float]) -> np.ndarray:
    """UR pose `[x, y, z, rx, ry, rz]` -> 4x4."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(pose[3:6], dtype=float)).as_matrix()
    T[:3, 3] = pose[:3]
    return T


def _default_factory(host: str, frequency_hz: float) -> tuple[Any, Any]:
    try:
        import rtde_control
        import rtde_receive
    except ImportError:
        raise DeviceError(
            "the UR16e driver needs ur_rtde: pip install 'rapid-disassembly[hardware]'"
        ) from None
    try:
        ctrl = rtde_control.RTDEControlInterface(host, frequency_hz)
        recv = rtde_receive.RTDEReceiveInterface(host, frequency_hz)
    except RuntimeError as exc:
        raise DeviceError(f"cannot reach the UR16e at {host}: {exc}") from None
    return ctrl, recv


class UR16eArm(Arm):
    """The UR16e at `host` (default `spec.devices.arm_host`).

    gantry: the gantry driver for joint 0 (connected by its owner); or gantry_position_m for a cell
    whose gantry does not move during this session.
    """

    name = "UR16e"
    supports_linear_moves = True
    supports_force_mode = True
    supports_lateral_compliance = True

    def __init__(
        self,
        spec: CellSpec | None = None,
        host: str | None = None,
        *,
        gantry: Gantry | None = None,
        gantry_position_m: float | None = None,
        rtde_factory: RtdeFactory | None = None,
        frequency_hz: float = 500.0,
    ) -> None:
        super().__init__(spec)
        self.host = host if host is not None else self.spec.devices.arm_host
        self.gantry = gantry
        self._fixed_gantry_m = gantry_position_m
        self._factory = rtde_factory or _default_factory
        self.frequency_hz = frequency_hz
        self._ctrl: Any = None
        self._recv: Any = None
        self._force_mode = False
        self._force_n = 0.0

    @property
    def in_force_mode(self) -> bool:
        return self._force_mode

    # ---- lifecycle -----------------------------------------------------------------------------
    def _connect(self) -> None:
        self._ctrl, self._recv = self._factory(self.host, self.frequency_hz)
        tool = self.spec.tool
        T_tcp = self.spec.T_tool0_tcp()
        if not self._ctrl.setTcp(T_to_pose(T_tcp)):
            raise DeviceError("the UR16e refused setTcp")
        cog = [0.0, 0.0, tool.flange_to_axis_m]
        if not self._ctrl.setPayload(tool.mass_kg, cog):
            raise DeviceError("the UR16e refused setPayload")

    def _disconnect(self) -> None:
        ctrl, recv = self._ctrl, self._recv
        self._ctrl = self._recv = None
        try:
            if ctrl is not None:
                if self._force_mode:
                    ctrl.forceModeStop()
                ctrl.stopScript()
                ctrl.disconnect()
        finally:
            self._force_mode = False
            if recv is not None:
                recv.disconnect()

    # ---- state ---------------------------------------------------------------------------------
    def _gantry_m(self) -> float:
        if self.gantry is not None:
            return self.gantry.position_m
        if self._fixed_gantry_m is not None:
            return self._fixed_gantry_m
        raise DeviceError("UR16eArm needs a gantry driver or gantry_position_m for joint 0")

    def _T_world_urbase(self, q0: float | None = None) -> np.ndarray:
        q0 = self._gantry_m() if q0 is None else q0
        return self.spec.T_world_gantry(q0) @ self.spec.T_gantry_urbase()

    def _check_safety(self, what: str) -> None:
        if self._recv.isProtectiveStopped() or self._recv.isEmergencyStopped():
            raise DeviceFault(
                f"UR16e {what}: the robot is protective- or emergency-stopped (safety mode "
                f"{self._recv.getSafetyMode()}); clear it on the teach pendant"
            )

    def _joint_positions(self) -> np.ndarray:
        return np.array([self._gantry_m(), *self._recv.getActualQ()], dtype=float)

    def T_world_tcp(self) -> np.ndarray:
        """The TCP pose in `world` as the controller measures it (its TCP is the socket tip)."""
        self._require_connected()
        return self._T_world_urbase() @ pose_to_T(self._recv.getActualTCPPose())

    def tcp_force(self) -> np.ndarray:
        """The measured TCP wrench `[Fx, Fy, Fz, Tx, Ty, Tz]` in the base frame [N, Nm]."""
        self._require_connected()
        return np.asarray(self._recv.getActualTCPForce(), dtype=float)

    # ---- motion --------------------------------------------------------------------------------
    def _move_gantry(self, q0: float, speed_m_s: float | None = None) -> None:
        if abs(q0 - self._gantry_m()) <= 1e-3:
            return
        if self.gantry is None:
            raise DeviceError(
                f"the target moves the gantry to {q0:.3f} m but UR16eArm has no gantry driver"
            )
        self.gantry.move_to(q0, speed_m_s=speed_m_s)

    def _move_to_joints(self, q: np.ndarray, speed_scale: float) -> None:
        t0 = time.monotonic()
        try:
            self._move_gantry(float(q[0]))
            speed = float(np.min(self.spec.qd_max[1:])) * speed_scale
            accel = float(np.min(self.spec.qdd_max[1:]))
            if not self._ctrl.moveJ([float(v) for v in q[1:]], speed, accel, False):
                self._check_safety("moveJ")
                raise DeviceFault("UR16e moveJ did not complete")
        finally:
            self._add_motion_time(time.monotonic() - t0)

    def _execute_trajectory(self, trajectory: JointTrajectory) -> None:
        t0 = time.monotonic()
        try:
            self._execute_segments(trajectory)
        finally:
            self._add_motion_time(time.monotonic() - t0)

    def _execute_segments(self, trajectory: JointTrajectory) -> None:
        t, q = trajectory.t_s, trajectory.q
        if len(t) < 2:
            return
        dq = np.abs(np.diff(q, axis=0))
        moves_gantry = dq[:, 0] > 1e-9
        moves_arm = np.any(dq[:, 1:] > 1e-9, axis=1)
        both = moves_gantry & moves_arm
        if np.any(both):
            i = int(np.argmax(both))
            raise DeviceError(
                f"trajectory samples {i}..{i + 1} move the gantry and the arm together; the real "
                "gantry is commanded point to point, so split the trajectory into gantry-only and "
                "arm-only segments"
            )
        kind = np.where(moves_gantry, 1, np.where(moves_arm, 2, 0))
        start = 0
        for end in range(1, len(kind) + 1):
            if end == len(kind) or kind[end] != kind[start]:
                if kind[start] == 1:
                    seg_t, seg_q = t[start : end + 1], q[start : end + 1, 0]
                    v = float(np.max(np.abs(np.diff(seg_q)) / np.diff(seg_t)))
                    self._move_gantry(float(seg_q[-1]), speed_m_s=min(v, self.spec.qd_max[0]))
                elif kind[start] == 2:
                    self._servo(t[start : end + 1], q[start : end + 1, 1:])
                start = end

    def _servo(self, t: np.ndarray, q_arm: np.ndarray) -> None:
        """Stream the arm segment to servoJ at the RTDE rate, linearly resampled."""
        dt = 1.0 / self.frequency_hz
        times = np.arange(t[0], t[-1] + 0.5 * dt, dt)
        samples = np.stack([np.interp(times, t, q_arm[:, j]) for j in range(6)], axis=1)
        ctrl = self._ctrl
        try:
            for qs in samples:
                t_start = ctrl.initPeriod()
                if not ctrl.servoJ(
                    [float(v) for v in qs], 0.0, 0.0, dt, _SERVO_LOOKAHEAD_S, _SERVO_GAIN
                ):
                    self._check_safety("servoJ")
                    raise DeviceFault("UR16e servoJ was rejected")
                ctrl.waitPeriod(t_start)
        finally:
            ctrl.servoStop()

    def _move_linear(self, T_world_tcp: np.ndarray, speed_m_s: float) -> None:
        T_urbase_tcp = invert(self._T_world_urbase()) @ T_world_tcp
        t0 = time.monotonic()
        try:
            if not self._ctrl.moveL(T_to_pose(T_urbase_tcp), speed_m_s, _LINEAR_ACCEL, False):
                self._check_safety("moveL")
                raise DeviceFault("UR16e moveL did not complete")
        finally:
            self._add_motion_time(time.monotonic() - t0)

    def _force_mode_command(self, selection: Sequence[int], limits: Sequence[float]) -> None:
        """forceMode in the TCP's current frame, pushing `_force_n` along its z."""
        task_frame = list(self._recv.getActualTCPPose())
        wrench = [0.0, 0.0, float(self._force_n), 0.0, 0.0, 0.0]
        if not self._ctrl.forceMode(
            task_frame, list(selection), wrench, _FORCE_MODE_TYPE, list(limits)
        ):
            self._check_safety("forceMode")
            raise DeviceFault("UR16e forceMode was rejected")

    def _start_force_mode(self, force_n: float) -> None:
        self._force_n = float(force_n)
        if not self._force_mode:
            self._ctrl.zeroFtSensor()
        self._force_mode_command(_SELECTION, FORCE_MODE_LIMITS)
        self._force_mode = True

    def _comply_laterally(self) -> float:
        """x and y compliant at 0 N (the push along z kept) until the TCP stops moving sideways
        or `LATERAL_TIMEOUT_S`; then z only again, in the settled pose's frame."""
        T0 = self.T_world_tcp()
        z = T0[:3, 2]
        t0 = time.monotonic()
        try:
            self._force_mode_command(_SELECTION_LATERAL, LATERAL_COMPLIANCE_LIMITS)
            last, still = T0[:3, 3], 0
            while still < _SETTLE_POLLS and time.monotonic() - t0 < LATERAL_TIMEOUT_S:
                time.sleep(_SETTLE_POLL_S)
                p = self.T_world_tcp()[:3, 3]
                d = p - last
                moved = float(np.linalg.norm(d - float(d @ z) * z))
                still = still + 1 if moved < LATERAL_SETTLE_M else 0
                last = p
            self._force_mode_command(_SELECTION, FORCE_MODE_LIMITS)
        finally:
            self._add_motion_time(time.monotonic() - t0)
        d = self.T_world_tcp()[:3, 3] - T0[:3, 3]
        return float(np.linalg.norm(d - float(d @ z) * z))

    def _stop_force_mode(self) -> None:
        self._ctrl.forceModeStop()
        self._force_mode = False

    def _stop(self) -> None:
        if self._force_mode:
            self._stop_force_mode()
        self._ctrl.stopJ(2.0, False)
