"""A test double of ur_rtde's `RTDEControlInterface` / `RTDEReceiveInterface` (the methods the UR16e
driver uses, with ur_rtde's signatures and return values), recording every control call.

It keeps a TCP pose in the controller's base frame. `moveL` / `servoJ` / `moveJ` complete at once.
In force mode the TCP moves along the task frame's z at the compliant-axis speed limit until it
meets a surface at `contact_depth()` below the pose where force mode started, and then stays on it
as it moves (the constant down-force keeps the socket on a rising fastener). Time is real time.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.devices.ur16e import T_to_pose, pose_to_T
from rapid.kinematics.fk import arm_link_transforms


class RobotState:
    def __init__(self, spec: CellSpec, q: np.ndarray, contact_depth: Callable[[], float] | None):
        self.spec = spec
        self.q = np.asarray(q, dtype=float)
        self.T_tool0_tcp = np.eye(4)
        self.contact_depth = contact_depth
        self.calls: list[tuple[float, str, tuple]] = []
        self.protective_stop = False
        self.force: dict | None = None
        self._T_tcp = self._fk()

    def _fk(self) -> np.ndarray:
        return arm_link_transforms(self.spec, self.q[1:])[-1] @ self.T_tool0_tcp

    def record(self, name: str, *args) -> None:
        self.calls.append((time.monotonic(), name, args))

    def names(self) -> list[str]:
        return [c[1] for c in self.calls]

    def tcp(self) -> np.ndarray:
        f = self.force
        if f is not None:
            now = time.monotonic()
            dt, f["t"] = now - f["t"], now
            depth = f["depth"] + f["speed"] * dt
            if self.contact_depth is not None:
                depth = min(depth, self.contact_depth())
            f["depth"] = depth
            T = f["frame"].copy()
            T[:3, 3] += depth * f["frame"][:3, 2]
            self._T_tcp = T
        return self._T_tcp


class FakeRTDEControl:
    def __init__(self, state: RobotState):
        self.s = state
        self.connected = True

    def setTcp(self, tcp_offset):  # noqa: N802 - ur_rtde's names
        self.s.record("setTcp", list(tcp_offset))
        self.s.T_tool0_tcp = pose_to_T(tcp_offset)
        self.s._T_tcp = self.s._fk()
        return True

    def setPayload(self, mass, cog):  # noqa: N802
        self.s.record("setPayload", mass, list(cog))
        return True

    def moveJ(self, q, speed=1.05, acceleration=1.4, asynchronous=False):  # noqa: N802
        self.s.record("moveJ", list(q), speed, acceleration, asynchronous)
        if self.s.protective_stop:
            return False
        self.s.q[1:] = q
        self.s._T_tcp = self.s._fk()
        return True

    def moveL(self, pose, speed=0.25, acceleration=1.2, asynchronous=False):  # noqa: N802
        self.s.record("moveL", list(pose), speed, acceleration, asynchronous)
        if self.s.protective_stop:
            return False
        self.s._T_tcp = pose_to_T(pose)
        return True

    def initPeriod(self):  # noqa: N802
        return time.monotonic()

    def waitPeriod(self, t_start):  # noqa: N802
        return None  # the double does not pace: tests stay fast

    def servoJ(self, q, speed, acceleration, time_s, lookahead_time, gain):  # noqa: N802
        self.s.record("servoJ", list(q), speed, acceleration, time_s, lookahead_time, gain)
        self.s.q[1:] = q
        return not self.s.protective_stop

    def servoStop(self, a=10.0):  # noqa: N802
        self.s.record("servoStop", a)
        return True

    def zeroFtSensor(self):  # noqa: N802
        self.s.record("zeroFtSensor")
        return True

    def forceMode(self, task_frame, selection_vector, wrench, type, limits):  # noqa: N802, A002
        self.s.record(
            "forceMode", list(task_frame), list(selection_vector), list(wrench), type, list(limits)
        )
        if len(task_frame) != 6 or len(selection_vector) != 6 or len(wrench) != 6:
            raise RuntimeError("forceMode: 6-vectors expected")
        self.s.force = {
            "frame": pose_to_T(task_frame),
            "depth": 0.0,
            "speed": float(limits[2]),
            "t": time.monotonic(),
        }
        return True

    def forceModeStop(self):  # noqa: N802
        self.s.record("forceModeStop")
        self.s.tcp()
        self.s.force = None
        return True

    def stopJ(self, a=2.0, asynchronous=False):  # noqa: N802
        self.s.record("stopJ", a, asynchronous)

    def stopScript(self):  # noqa: N802
        self.s.record("stopScript")

    def disconnect(self):
        self.s.record("disconnect")
        self.connected = False

    def isConnected(self):  # noqa: N802
        return self.connected


class FakeRTDEReceive:
    def __init__(self, state: RobotState):
        self.s = state

    def getActualQ(self):  # noqa: N802
        return list(self.s.q[1:])

    def getActualTCPPose(self):  # noqa: N802
        return T_to_pose(self.s.tcp())

    def getActualTCPForce(self):  # noqa: N802
        f = self.s.force
        return [0.0, 0.0, -10.0 if f is not None else 0.0, 0.0, 0.0, 0.0]

    def isProtectiveStopped(self):  # noqa: N802
        return self.s.protective_stop

    def isEmergencyStopped(self):  # noqa: N802
        return False

    def getSafetyMode(self):  # noqa: N802
        return 3 if self.s.protective_stop else 1

    def disconnect(self):
        self.s.record("receive.disconnect")


def make_factory(state: RobotState):
    """An `rtde_factory` for `UR16eArm` bound to `state`."""

    def factory(host: str, frequency_hz: float):
        state.record("connect", host, frequency_hz)
        return FakeRTDEControl(state), FakeRTDEReceive(state)

    return factory
