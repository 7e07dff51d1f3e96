"""The twin arm: executes joint trajectories on the world within the spec, refuses the rest; the
gantry through its real protocol; straight lines; force mode riding a fastener as it backs out."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from rapid.cell.spec import CellSpec, Endpoint
from rapid.devices.interfaces import FORCE_MODE_SPEED_M_S, JointTrajectory
from rapid.devices.ur16e import FORCE_MODE_LIMITS
from rapid.errors import (
    DeviceError,
    DeviceNotConnectedError,
    UnreachableError,
    WorkspaceViolation,
)
from rapid.geometry import rot_x
from rapid.kinematics.fk import fk_tcp
from rapid.kinematics.gantry import GantryIK
from rapid.twin.arm import TwinArm, trapezoid_trajectory
from rapid.twin.world import NominalPart, World, WorldConfig


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


def _world(spec, **kw) -> World:
    T = np.eye(4)
    T[:3, 3] = (0.2, 0.3, 0.16)  # a nut on the cover's panel
    return World(spec, [NominalPart("n1", "nut", T)], seed=0, config=WorldConfig.exact(**kw))


def _q_near(spec, q_from):
    q = np.array(q_from, dtype=float)
    q[0] += 0.2
    q[1] += 0.15
    q[5] -= 0.2
    return q


def test_trapezoid_respects_speed_and_acceleration_limits(spec):
    q0 = spec.q_home()
    q1 = _q_near(spec, q0)
    traj = trapezoid_trajectory(spec, q0, q1)
    np.testing.assert_allclose(traj.q[0], q0)
    np.testing.assert_allclose(traj.q[-1], q1, atol=1e-12)
    dt = np.diff(traj.t_s)
    qd = np.diff(traj.q, axis=0) / dt[:, None]
    assert np.all(np.abs(qd) <= spec.qd_max * (1 + 1e-6))
    qdd = np.diff(qd, axis=0) / dt[1:, None]
    assert np.all(np.abs(qdd) <= spec.qdd_max * 1.05)
    slow = trapezoid_trajectory(spec, q0, q1, speed_scale=0.25)
    assert slow.duration_s >= 2 * traj.duration_s - 1e-9  # at least sqrt(1 / 0.25)


def test_move_to_joints_moves_the_world(spec):
    world = _world(spec)
    goal = _q_near(spec, world.q)
    with TwinArm(spec, world) as arm:
        v0 = world.version
        arm.move_to_joints(goal)
        np.testing.assert_allclose(arm.joint_positions(), goal, atol=1e-12)
        assert world.version > v0 and arm.motion_time_s > 0
        np.testing.assert_allclose(arm.T_world_tcp(), fk_tcp(spec, goal))


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({0: 2.5}, "gantry"),  # beyond the 2.1 m travel
        ({3: 3.5}, "j3"),  # the elbow's +-pi limit
        ("below", "TCP"),  # the socket below the envelope's floor (into the pack)
    ],
)
def test_targets_outside_the_spec_are_refused_and_nothing_moves(spec, change, match):
    world = _world(spec)
    q = world.q
    if change == "below":
        T = fk_tcp(spec, q)
        T[2, 3] = spec.workspace.min.z - 0.02
        q = GantryIK(spec).solve(T, q).best
        assert q is not None
    else:
        for j, v in change.items():
            q[j] = v
    with TwinArm(spec, world) as arm:
        before = world.q
        v0 = world.version
        with pytest.raises(WorkspaceViolation, match=match):
            arm.move_to_joints(q)
        np.testing.assert_array_equal(world.q, before)
        assert world.version == v0


def test_trajectories_too_fast_or_not_starting_here_are_refused(spec):
    world = _world(spec)
    q0 = world.q
    q1 = _q_near(spec, q0)
    with TwinArm(spec, world) as arm:
        fast = JointTrajectory(np.array([0.0, 0.01]), np.stack([q0, q1]))
        with pytest.raises(WorkspaceViolation, match="speed"):
            arm.execute_trajectory(fast)
        elsewhere = trapezoid_trajectory(spec, q1, q0)
        with pytest.raises(WorkspaceViolation, match="starts"):
            arm.execute_trajectory(elsewhere)
        np.testing.assert_array_equal(world.q, q0)
        arm.execute_trajectory(trapezoid_trajectory(spec, q0, q1))
        np.testing.assert_allclose(world.q, q1, atol=1e-12)


def test_joint_path_leaving_the_envelope_midway_is_refused(spec):
    """Both ends inside, the straight joint-space path between them dips out of the envelope."""
    world = _world(spec)
    q0 = world.q
    ik = GantryIK(spec)
    T = fk_tcp(spec, q0)
    sols = ik.solve(T, q0).q  # other branches for the same TCP pose
    far = [q for q in sols if np.abs(q[1:] - q0[1:]).max() > 2.0]
    assert far
    with TwinArm(spec, world) as arm:
        refused = 0
        for q in far:
            try:
                arm.move_to_joints(q)
            except WorkspaceViolation:
                refused += 1
                continue
            arm.move_to_joints(q0)
        assert refused >= 1


def test_not_connected_is_an_error(spec):
    arm = TwinArm(spec, _world(spec))
    with pytest.raises(DeviceNotConnectedError):
        arm.move_to_joints(spec.q_home())


def test_gantry_axis_goes_through_the_real_protocol(spec):
    """Joint 0 is commanded through `SocketGantry` to the gantry simulator on a real socket."""
    from rapid.devices.gantry import SocketGantry
    from rapid.twin.simulators.gantry_server import GantrySimServer

    world = _world(spec)
    with GantrySimServer(spec, port=0, position_m=float(world.q[0])) as sim:
        host, port = sim.address
        gantry = SocketGantry(spec, Endpoint(host=host, port=port))
        goal = world.q
        goal[0] += 0.05
        goal[2] += 0.05
        with TwinArm(spec, world, gantry=gantry) as arm:
            arm.move_to_joints(goal)
            assert abs(sim.true_position_m - goal[0]) < 1e-3  # the simulator's carriage moved
            assert abs(arm.joint_positions()[0] - goal[0]) <= spec.gantry.encoder_resolution_m
            assert arm.joint_positions()[2] == pytest.approx(goal[2])
        assert not gantry.is_connected  # the arm connected it, the arm let it go


def test_move_linear_follows_a_straight_line(spec):
    world = _world(spec)
    with TwinArm(spec, world) as arm:
        T0 = arm.T_world_tcp()
        T1 = T0.copy()
        T1[:3, 3] += (0.05, -0.03, 0.04)
        traj = arm.linear_path(T1, 0.05)
        p = fk_tcp(spec, traj.q)[:, :3, 3]
        d = T1[:3, 3] - T0[:3, 3]
        off_line = np.linalg.norm(np.cross(p - T0[:3, 3], d / np.linalg.norm(d)), axis=1)
        assert off_line.max() < 1e-6
        assert np.all(traj.q[:, 0] == traj.q[0, 0])  # the gantry stays
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(traj.t_s)
        assert speed.max() <= 0.05 * (1 + 1e-6)
        arm.move_linear(T1, 0.05)
        np.testing.assert_allclose(arm.T_world_tcp(), T1, atol=1e-9)
        far = T1.copy()
        far[2, 3] = 0.5  # below the envelope
        with pytest.raises(WorkspaceViolation):
            arm.move_linear(far, 0.05)


def test_a_straight_line_that_would_jump_branch_is_refused_and_nothing_moves(spec):
    # wrist 3 a few hundredths short of its +2 pi limit: a line that turns it on past the limit
    # has, beyond there, only the solution a full turn back, which a real arm cannot jump to
    world = _world(spec)
    q0 = spec.q_home()
    q0[6] = 2 * math.pi - 0.05
    world.set_q(q0)
    past = q0.copy()
    past[6] += 0.3
    with TwinArm(spec, world) as arm:
        with pytest.raises(UnreachableError, match="leaves the arm's branch"):
            arm.move_linear(fk_tcp(spec, past), 0.05)
        np.testing.assert_array_equal(world.q, q0)
        back = q0.copy()
        back[6] -= 0.3  # the same turn the other way stays on the branch
        arm.move_linear(fk_tcp(spec, back), 0.05)
        np.testing.assert_allclose(world.q[1:], back[1:], atol=1e-6)


def test_force_mode_seats_the_socket_and_rides_the_fastener_out(spec):
    world = _world(spec)
    nut = world.ground_truth().parts["n1"]
    T_above = nut.T_world_part @ rot_x(math.pi)
    T_above[:3, 3] += 0.01 * nut.T_world_part[:3, 2]  # 1 cm above, socket pointing down
    q = GantryIK(spec).solve(T_above, world.q).best
    with TwinArm(spec, world) as arm:
        arm.move_to_joints(q)
        assert world.fastener_at(arm.T_world_tcp()) is None  # not seated yet
        assert arm.force_n == 0.0
        t0 = arm.motion_time_s
        arm.start_force_mode(10.0)
        assert arm.in_force_mode and arm.force_n == 10.0
        assert world.fastener_at(arm.T_world_tcp()) == "n1"  # seated on it
        # the descent runs at the speed cap the UR driver gives force mode (parity): 1 cm
        assert FORCE_MODE_LIMITS[2] == FORCE_MODE_SPEED_M_S
        descent_s = arm.motion_time_s - t0
        assert descent_s == pytest.approx(0.01 / FORCE_MODE_SPEED_M_S, rel=0.1), descent_s
        with pytest.raises(DeviceError, match="force mode"):
            arm.move_to_joints(q)
        pitch = nut.thread.pitch_m
        world.turn_fastener("n1", 2 * math.pi * 5)  # 5 turns out: 6.25 mm up
        deadline = time.monotonic() + 2.0
        top = world.ground_truth().parts["n1"].p_world
        while time.monotonic() < deadline:
            gap = float(np.dot(arm.T_world_tcp()[:3, 3] - top, nut.T_world_part[:3, 2]))
            if abs(gap) < 1e-3:
                break
            time.sleep(0.01)
        assert abs(gap) < 1e-3, gap  # the socket followed the nut up
        assert top[2] - nut.p_world[2] == pytest.approx(5 * pitch)
        assert world.fastener_at(arm.T_world_tcp()) == "n1"
        arm.stop_force_mode()
        assert not arm.in_force_mode and arm.force_n == 0.0
        arm.move_to_joints(q)  # free to move again


def test_the_true_arm_places_the_socket_and_lateral_compliance_centres_it(spec):
    from rapid.twin.kinematic_error import ArmErrorConfig

    # an arm whose kinematics differ from the spec's: the nominal IK misses the nut's axis
    world = _world(spec, arm_error=ArmErrorConfig(length_sigma_m=0.001))
    nut = world.ground_truth().parts["n1"]
    z = nut.T_world_part[:3, 2]
    T_above = nut.T_world_part @ rot_x(math.pi)
    T_above[:3, 3] += 0.01 * z
    q = GantryIK(spec).solve(T_above, world.q).best
    with TwinArm(spec, world, lateral_clearance_m=0.0001) as arm:
        arm.move_to_joints(q)
        np.testing.assert_allclose(arm.T_world_tcp(), fk_tcp(spec, q), atol=1e-12)  # believed pose
        d = world.true_tcp()[:3, 3] - nut.p_world
        miss = float(np.linalg.norm(d - np.dot(d, z) * z))
        assert 0.0005 < miss < 0.006, miss  # where the tool truly is
        with pytest.raises(DeviceError, match="needs force mode"):
            arm.comply_laterally()  # lateral compliance is a variant of force mode
        arm.start_force_mode(10.0)
        assert arm.comply_laterally() == 0.0  # no seat sensor attached: nothing holds the socket
        arm.attach_seat_sensor(lambda: "n1")
        moved = arm.comply_laterally()
        d = world.true_tcp()[:3, 3] - nut.p_world
        lateral = float(np.linalg.norm(d - np.dot(d, z) * z))
        assert lateral <= 0.0001 + 1e-6 and moved == pytest.approx(miss, abs=2e-4)
        time.sleep(0.05)  # the force-mode follower keeps the centred line
        d = world.true_tcp()[:3, 3] - nut.p_world
        assert float(np.linalg.norm(d - np.dot(d, z) * z)) <= 0.0001 + 1e-6
        arm.stop_force_mode()
