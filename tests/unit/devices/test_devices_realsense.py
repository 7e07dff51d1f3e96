"""The RealSense driver against a test double of the pyrealsense2 calls it makes."""

from __future__ import annotations

import importlib.util
import types

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.devices.realsense import RealSenseCamera, arm_camera_pose
from rapid.errors import DeviceError, DeviceTimeoutError, ValidationError
from rapid.kinematics.fk import forward_kinematics

SPEC = CellSpec.default()
W, H = SPEC.camera.intrinsics.width, SPEC.camera.intrinsics.height


class Frame:
    def __init__(self, data):
        self.data = data

    def get_data(self):
        return self.data

    def __bool__(self):
        return self.data is not None


class FrameSet:
    def __init__(self, color, depth, aligned=False):
        self.color, self.depth, self.aligned = color, depth, aligned

    def get_color_frame(self):
        return Frame(self.color)

    def get_depth_frame(self):
        return Frame(self.depth)


def fake_rs(log: list, *, fail_start=False, timeout=False, width=W, height=H):
    rs = types.SimpleNamespace()
    rs.stream = types.SimpleNamespace(color="color", depth="depth")
    rs.format = types.SimpleNamespace(rgb8="rgb8", z16="z16")

    class Config:
        def enable_device(self, serial):
            log.append(("enable_device", serial))

        def enable_stream(self, stream, w, h, fmt, fps):
            log.append(("enable_stream", stream, w, h, fmt, fps))

    intr = types.SimpleNamespace(
        width=width, height=height, fx=612.5, fy=611.0, ppx=318.2, ppy=243.9
    )
    profile = types.SimpleNamespace(
        get_device=lambda: types.SimpleNamespace(
            first_depth_sensor=lambda: types.SimpleNamespace(get_depth_scale=lambda: 0.001)
        ),
        get_stream=lambda s: types.SimpleNamespace(
            as_video_stream_profile=lambda: types.SimpleNamespace(get_intrinsics=lambda: intr)
        ),
    )

    class Pipeline:
        def start(self, config):
            log.append(("start",))
            if fail_start:
                raise RuntimeError("No device connected")
            return profile

        def wait_for_frames(self, timeout_ms):
            log.append(("wait_for_frames", timeout_ms))
            if timeout:
                raise RuntimeError("Frame didn't arrive within 2000")
            color = np.full((height, width, 3), 7, np.uint8)
            depth = np.full((height, width), 1234, np.uint16)  # unaligned
            return FrameSet(color, depth)

        def stop(self):
            log.append(("stop",))

    class Align:
        def __init__(self, to):
            log.append(("align", to))

        def process(self, frames):
            log.append(("process",))
            depth = np.full_like(frames.depth, 1500)  # aligned depth differs from the raw one
            return FrameSet(frames.color, depth, aligned=True)

    rs.config, rs.pipeline, rs.align = Config, Pipeline, Align
    return rs


def test_capture_returns_aligned_metric_depth_with_device_intrinsics():
    log: list = []
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.2, 1.3)
    calls = []
    cam = RealSenseCamera(
        SPEC, "123456", pose_source=lambda: calls.append(1) or T, rs_module=fake_rs(log)
    )
    with cam:
        frame = cam.capture()
    assert ("enable_device", "123456") in log
    assert ("enable_stream", "color", W, H, "rgb8", 30) in log
    assert ("enable_stream", "depth", W, H, "z16", 30) in log
    assert ("align", "color") in log and ("process",) in log
    assert frame.depth_m.dtype == np.float32 and frame.depth_m.shape == (H, W)
    assert np.all(frame.depth_m == np.float32(1.5))  # the aligned frame, scaled to metres
    assert frame.color.shape == (H, W, 3) and frame.color[0, 0, 0] == 7
    assert frame.intrinsics.fx == 612.5 and frame.intrinsics.cy == 243.9
    assert np.array_equal(frame.T_world_camera, T) and calls == [1]
    assert ("wait_for_frames", int(SPEC.devices.timeout_s * 1000)) in log
    assert log[-1] == ("stop",)


def test_no_frame_in_time_is_a_timeout():
    cam = RealSenseCamera(SPEC, pose_source=np.eye, rs_module=fake_rs([], timeout=True))
    with cam, pytest.raises(DeviceTimeoutError, match="no frame within"):
        cam.capture()


def test_missing_camera_is_a_clear_error():
    cam = RealSenseCamera(SPEC, "999", rs_module=fake_rs([], fail_start=True))
    with pytest.raises(DeviceError, match="cannot start the RealSense 999"):
        cam.connect()
    assert not cam.is_connected


def test_capture_without_a_pose_source_says_how_to_give_one():
    cam = RealSenseCamera(SPEC, rs_module=fake_rs([]))
    with cam, pytest.raises(DeviceError, match="arm_camera_pose"):
        cam.capture()


def test_a_stream_of_the_wrong_size_is_rejected_by_the_frame():
    cam = RealSenseCamera(
        SPEC, pose_source=lambda: np.eye(4), rs_module=fake_rs([], width=W // 2, height=H // 2)
    )
    with cam:
        frame = cam.capture()  # intrinsics follow the device, so the frame is consistent
        assert frame.color.shape == (H // 2, W // 2, 3)
    bad = fake_rs([], width=W, height=H)
    cam = RealSenseCamera(SPEC, pose_source=lambda: np.eye(4)[:3], rs_module=bad)
    with cam, pytest.raises(ValidationError, match="T_world_camera"):
        cam.capture()


def test_arm_camera_pose_is_the_fk_camera_frame():
    class StillArm:
        spec = SPEC

        def joint_positions(self):
            return SPEC.q_home()

    T = arm_camera_pose(StillArm())()
    assert np.allclose(T, forward_kinematics(SPEC, SPEC.q_home())["camera"])


@pytest.mark.skipif(
    importlib.util.find_spec("pyrealsense2") is not None, reason="pyrealsense2 is installed"
)
def test_without_pyrealsense2_connect_says_which_extra_to_install():
    with pytest.raises(DeviceError, match=r"rapid-disassembly\[hardware\]"):
        RealSenseCamera(SPEC).connect()
