"""`RealSenseCamera`: the wrist Intel RealSense D435i through `pyrealsense2` (the `hardware` extra).

Colour (RGB8) and depth (Z16) at the spec's resolution; depth is aligned to colour by the SDK and
scaled to metres; the intrinsics are the device's calibrated colour intrinsics. The camera does not
know where it is: `pose_source()` gives `T_world_camera` at capture time (for the wrist camera,
`arm_camera_pose(arm)`: forward kinematics of the measured joints).

`pyrealsense2` is imported only in `connect()`; tests pass `rs_module` with a test double.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rapid.cell.spec import CameraIntrinsics, CellSpec
from rapid.devices.interfaces import Arm, Camera, RGBDFrame
from rapid.errors import DeviceError, DeviceTimeoutError

__all__ = ["RealSenseCamera", "arm_camera_pose"]


def arm_camera_pose(arm: Arm) -> Callable[[], np.ndarray]:
    """`T_world_camera` of the wrist camera from the arm's measured joints."""

    def pose() -> np.ndarray:
        from rapid.kinematics.fk import forward_kinematics

        return forward_kinematics(arm.spec, arm.joint_positions())["camera"]

    return pose


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise DeviceError(
            "the RealSense driver needs pyrealsense2: pip install 'rapid-disassembly[hardware]'"
        ) from None
    return rs


class RealSenseCamera(Camera):
    """The RealSense with `serial` (default `spec.devices.camera_serial`; empty: the first found)."""

    name = "RealSense"

    def __init__(
        self,
        spec: CellSpec | None = None,
        serial: str | None = None,
        *,
        pose_source: Callable[[], np.ndarray] | None = None,
        fps: int = 30,
        rs_module: Any = None,
    ) -> None:
        super().__init__(spec)
        self.serial = serial if serial is not None else self.spec.devices.camera_serial
        self.pose_source = pose_source
        self.fps = fps
        self._rs = rs_module
        self._pipeline: Any = None
        self._align: Any = None
        self._depth_scale = 0.0
        self._device_intrinsics: CameraIntrinsics | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The device's colour intrinsics once connected, the spec's before."""
        return self._device_intrinsics or self.spec.camera.intrinsics

    def _connect(self) -> None:
        rs = self._rs if self._rs is not None else _import_rs()
        want = self.spec.camera.intrinsics
        pipeline, config = rs.pipeline(), rs.config()
        if self.serial:
            config.enable_device(self.serial)
        config.enable_stream(rs.stream.color, want.width, want.height, rs.format.rgb8, self.fps)
        config.enable_stream(rs.stream.depth, want.width, want.height, rs.format.z16, self.fps)
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise DeviceError(
                f"cannot start the RealSense {self.serial or '(first found)'} at "
                f"{want.width}x{want.height} {self.fps} fps: {exc}"
            ) from None
        self._depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._device_intrinsics = want.model_copy(
            update={
                "width": int(intr.width),
                "height": int(intr.height),
                "fx": float(intr.fx),
                "fy": float(intr.fy),
                "cx": float(intr.ppx),
                "cy": float(intr.ppy),
            }
        )
        self._align = rs.align(rs.stream.color)
        self._pipeline = pipeline

    def _disconnect(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        self._device_intrinsics = None
        if pipeline is not None:
            pipeline.stop()

    def _capture(self) -> RGBDFrame:
        if self.pose_source is None:
            raise DeviceError(
                "RealSenseCamera needs pose_source to stamp T_world_camera, e.g. "
                "pose_source=arm_camera_pose(arm)"
            )
        timeout_ms = int(self.spec.devices.timeout_s * 1000)
        try:
            frames = self._pipeline.wait_for_frames(timeout_ms)
        except RuntimeError as exc:
            raise DeviceTimeoutError(
                f"the RealSense sent no frame within {timeout_ms} ms: {exc}"
            ) from None
        t = time.monotonic()
        T_world_camera = np.asarray(self.pose_source(), dtype=float)
        aligned = self._align.process(frames)
        color_frame, depth_frame = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color_frame or not depth_frame:
            raise DeviceError("the RealSense returned a frame set without colour or depth")
        color = np.array(np.asanyarray(color_frame.get_data()), dtype=np.uint8, copy=True)
        z16 = np.asanyarray(depth_frame.get_data())
        depth_m = (z16.astype(np.float64) * self._depth_scale).astype(np.float32)
        return RGBDFrame(
            color=color,
            depth_m=depth_m,
            intrinsics=self.intrinsics,
            T_world_camera=T_world_camera,
            timestamp_s=t,
            meta={"serial": self.serial, "depth_scale": self._depth_scale},
        )
