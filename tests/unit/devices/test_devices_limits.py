"""Target validation: hostile inputs are refused with the value and the bound, never clamped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.devices import limits
from rapid.devices.interfaces import JointTrajectory, RGBDFrame
from rapid.errors import ValidationError, WorkspaceViolation

SPEC = CellSpec.default()
HOSTILE = ["", "not-a-number", "nan", "1e999", None, [1.0], float("nan"), float("inf"), -math.inf]


@pytest.mark.parametrize("value", HOSTILE)
def test_hostile_gantry_positions_are_refused(value):
    with pytest.raises(WorkspaceViolation, match="gantry position"):
        limits.check_gantry_position(SPEC, value)


@pytest.mark.parametrize(
    "value, ok", [(0.0, True), (2.1, True), (-1e-6, False), (2.1 + 1e-6, False)]
)
def test_gantry_travel_bounds_are_inclusive(value, ok):
    if ok:
        assert limits.check_gantry_position(SPEC, value) == value
    else:
        with pytest.raises(WorkspaceViolation, match=r"outside the travel \[0, 2.100\] m"):
            limits.check_gantry_position(SPEC, value)


def test_gantry_speed_defaults_to_the_scaled_maximum_and_refuses_more():
    slow = SPEC.model_copy(update={"safety": SPEC.safety.model_copy(update={"speed_scale": 0.5})})
    assert limits.check_gantry_speed(slow, None) == pytest.approx(0.5)
    with pytest.raises(WorkspaceViolation, match="0.6000 m/s is outside"):
        limits.check_gantry_speed(slow, 0.6)
    for bad in (0.0, -0.1, *[h for h in HOSTILE if h is not None]):
        with pytest.raises(WorkspaceViolation):
            limits.check_gantry_speed(SPEC, bad)


def test_joint_targets_name_the_joint_and_its_limits():
    q = SPEC.q_home().copy()
    q[3] = 3.5
    with pytest.raises(
        WorkspaceViolation, match=r"j3 = 3.5000 rad is outside the limits \[-3.1416"
    ):
        limits.check_joints(SPEC, q)
    with pytest.raises(WorkspaceViolation, match=r"shape \(7,\)"):
        limits.check_joints(SPEC, q[:6])
    with pytest.raises(WorkspaceViolation, match="not numeric"):
        limits.check_joints(SPEC, ["a"] * 7)
    assert np.array_equal(limits.check_joints(SPEC, SPEC.q_home()), SPEC.q_home())


def test_trajectory_checks_every_sample_and_speed():
    t = np.linspace(0, 1, 11)
    q = np.tile(SPEC.q_home(), (11, 1))
    q[:, 0] += np.linspace(0, 0.5, 11)  # 0.5 m/s
    limits.check_trajectory(SPEC, t, q)
    q_fast = q.copy()
    q_fast[5:, 0] += 0.2  # a 0.2 m jump in 0.1 s
    with pytest.raises(WorkspaceViolation, match="between samples 4 and 5: gantry speed"):
        limits.check_trajectory(SPEC, t, q_fast)
    q_out = q.copy()
    q_out[7, 2] = 7.0
    with pytest.raises(WorkspaceViolation, match=r"trajectory.q\[7\]: j2"):
        limits.check_trajectory(SPEC, t, q_out)


@pytest.mark.parametrize(
    "t, q, path",
    [
        (np.array([0.0, 0.0]), np.zeros((2, 7)), "t_s"),
        (np.array([0.0, 1.0]), np.zeros((3, 7)), "q"),
        (np.array([0.0, np.nan]), np.zeros((2, 7)), "t_s"),
        (np.zeros((2, 2)), np.zeros((2, 7)), "t_s"),
        (np.array([]), np.zeros((0, 7)), "t_s"),
    ],
)
def test_malformed_trajectories_name_the_field(t, q, path):
    with pytest.raises(ValidationError) as exc:
        JointTrajectory(t, q)
    assert exc.value.path == path


def test_tcp_targets_must_be_rigid_and_inside_the_envelope():
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.0, 1.0)
    limits.check_tcp_target(SPEC, T)
    skew = T.copy()
    skew[0, 1] = 0.3
    with pytest.raises(WorkspaceViolation, match="orthonormal"):
        limits.check_tcp_target(SPEC, skew)
    high = T.copy()
    high[2, 3] = 1.7
    with pytest.raises(WorkspaceViolation, match="z = 1.7000 m is outside the workspace envelope"):
        limits.check_tcp_target(SPEC, high)


@pytest.mark.parametrize("duty", [-0.01, 1.01, *HOSTILE])
def test_bad_duties_are_refused(duty):
    with pytest.raises(WorkspaceViolation):
        limits.check_duty(duty)


def test_rgbd_frame_validates_shapes_and_types():
    intr = SPEC.camera.intrinsics
    color = np.zeros((intr.height, intr.width, 3), np.uint8)
    depth = np.zeros((intr.height, intr.width), np.float32)
    RGBDFrame(color, depth, intr, np.eye(4), 0.0)
    with pytest.raises(ValidationError) as exc:
        RGBDFrame(color, depth.astype(np.float64), intr, np.eye(4), 0.0)
    assert exc.value.path == "depth_m"
    with pytest.raises(ValidationError) as exc:
        RGBDFrame(color[:, :-1], depth, intr, np.eye(4), 0.0)
    assert exc.value.path == "color"
    with pytest.raises(ValidationError) as exc:
        RGBDFrame(color, depth, intr, np.full((4, 4), np.nan), 0.0)
    assert exc.value.path == "T_world_camera"
