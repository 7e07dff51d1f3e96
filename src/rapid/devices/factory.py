"""`connect_devices(spec)`: the cell's drivers, at the endpoints `cell.toml` names.

The gantry and the nut-runner are always driven by their socket drivers; `spec.devices.mode`
decides what answers: `sim` the simulators `rapid sim up` serves on loopback, `real` the hardware.
In `real` mode the arm and camera are the UR16e and RealSense drivers; in `sim` mode the twin
provides them (pass `arm=` and `camera=`), else they are None.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from rapid.cell.spec import CellSpec
from rapid.devices.gantry import SocketGantry
from rapid.devices.interfaces import Arm, Camera, Device, Gantry, NutRunner
from rapid.devices.nutrunner import SocketNutRunner
from rapid.errors import ConfigError, DeviceError

__all__ = ["DeviceSet", "open_devices", "connect_devices"]

_LOOPBACK = ("127.0.0.1", "localhost", "::1")


@dataclass
class DeviceSet:
    """The cell's devices. A context manager: connects in order, stops and disconnects in reverse."""

    spec: CellSpec
    gantry: Gantry
    nutrunner: NutRunner
    arm: Arm | None = None
    camera: Camera | None = None

    def devices(self) -> list[Device]:
        return [d for d in (self.gantry, self.nutrunner, self.arm, self.camera) if d is not None]

    def connect(self) -> DeviceSet:
        done: list[Device] = []
        try:
            for d in self.devices():
                d.connect()
                done.append(d)
        except BaseException:
            for d in reversed(done):
                with contextlib.suppress(DeviceError):
                    d.disconnect()
            raise
        return self

    def disconnect(self) -> None:
        for d in reversed(self.devices()):
            with contextlib.suppress(DeviceError):
                if d.is_connected:
                    d.stop()
            with contextlib.suppress(DeviceError):
                d.disconnect()

    def __enter__(self) -> DeviceSet:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.disconnect()


def open_devices(
    spec: CellSpec | None = None,
    *,
    arm: Arm | None = None,
    camera: Camera | None = None,
    nutrunner_udp_port: int | None = None,
) -> DeviceSet:
    """The drivers for `spec` (not yet connected)."""
    spec = spec if spec is not None else CellSpec.default()
    dev = spec.devices
    if dev.mode == "sim":
        for name, ep in (("gantry", dev.gantry), ("nutrunner", dev.nutrunner)):
            if ep.host not in _LOOPBACK:
                raise ConfigError(
                    f"devices.{name}.host = {ep.host!r} but devices.mode = 'sim': the simulators "
                    "serve on loopback (127.0.0.1); set devices.mode = 'real' for hardware"
                )
    gantry = SocketGantry(spec)
    nutrunner = SocketNutRunner(spec, udp_port=nutrunner_udp_port)
    if dev.mode == "real":
        from rapid.devices.realsense import RealSenseCamera, arm_camera_pose
        from rapid.devices.ur16e import UR16eArm

        arm = arm if arm is not None else UR16eArm(spec, gantry=gantry)
        if camera is None:
            camera = RealSenseCamera(spec, pose_source=arm_camera_pose(arm))
    return DeviceSet(spec, gantry, nutrunner, arm, camera)


def connect_devices(spec: CellSpec | None = None, **kw) -> DeviceSet:
    """`open_devices(spec, **kw).connect()`: use it as `with connect_devices(spec) as cell: ...`."""
    return open_devices(spec, **kw).connect()
