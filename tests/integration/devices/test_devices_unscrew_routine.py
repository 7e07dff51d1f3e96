"""The force-mode unscrew routine: the UR16e driver (through its RTDE test double) and the real
nut-runner driver against the tool-board simulator, whose fastener backs out as the motor turns it;
and the UR16e with the real gantry driver against the gantry simulator."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from rapid.cell.spec import Endpoint
from rapid.devices.gantry import SocketGantry
from rapid.devices.interfaces import JointTrajectory
from rapid.devices.unscrew import unscrew
from rapid.devices.ur16e import UR16eArm, pose_to_T
from rapid.errors import WorkspaceViolation
from rapid.geometry import rot_x, translation
from rapid.twin.simulators.fastener_load import ThreadedFastener

_spec = importlib.util.spec_from_file_location(
    "devices_rtde_double", Path(__file__).parents[2] / "unit" / "devices" / "rtde_double.py"
)
rtde_double = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rtde_double)

APPROACH_M = 0.01
T_WORLD_FASTENER = translation(1.05, 0.20, 0.86) @ rot_x(math.pi)  # on the cover, socket down


def make_arm(spec, robot, **kw):
    kw.setdefault("gantry_position_m", 1.05)
    return UR16eArm(spec, rtde_factory=rtde_double.make_factory(robot), **kw)


@pytest.fixture
def seated(fast_spec, nr_sim):
    """A robot whose socket meets the fastener 1 cm below the approach pose and rides up with it."""
    state = {"fastener": None}

    def contact_depth():
        f = state["fastener"]
        return math.inf if f is None else APPROACH_M - f.axial_travel_m

    robot = rtde_double.RobotState(fast_spec, fast_spec.q_home(), contact_depth)
    return robot, state


def test_unscrew_follows_the_fastener_out_and_issues_the_research_sequence(
    fast_spec, nr_sim, nutrunner, seated
):
    robot, state = seated
    fastener = ThreadedFastener(breakaway_nm=15.0, thread_length_m=0.004, pitch_m=0.001)
    state["fastener"] = fastener
    nr_sim.engage(fastener)
    with make_arm(fast_spec, robot) as arm:
        result = unscrew(
            arm, nutrunner, T_WORLD_FASTENER, thread_length_m=0.004, pitch_m=0.001, rpm=480
        )
    assert result.outcome == "removed", result.events
    assert fastener.axial_travel_m >= 0.9 * 0.004
    assert result.rise_m == pytest.approx(0.004, abs=0.0006)
    assert result.contact_depth_m == pytest.approx(APPROACH_M, abs=2e-4)
    assert len(result.current) > 50 and result.current.current_a.max() > 8.0

    names = [n for n in robot.names() if n not in ("servoJ",)]
    assert names == [
        "connect",
        "setTcp",
        "setPayload",
        "moveL",
        "zeroFtSensor",
        "forceMode",
        "forceModeStop",
        "moveL",
        "stopJ",
        "stopScript",
        "disconnect",
        "receive.disconnect",
    ]
    calls = {c[1]: c for c in robot.calls}
    T_world_base = fast_spec.T_world_gantry(1.05) @ fast_spec.T_gantry_urbase()
    above = T_world_base @ pose_to_T(robot.calls[3][2][0])
    assert np.allclose(above[:3, 3], [1.05, 0.20, 0.87], atol=1e-9)  # 1 cm above, along -z
    assert calls["forceMode"][2][2] == [0.0, 0.0, fast_spec.safety.contact_force_n, 0, 0, 0]
    # the motor ran only in force mode, after contact, and stopped before force mode ended
    on = [t for t, running in nr_sim.motor_log if running]
    off = [t for t, running in nr_sim.motor_log if not running and t > on[0]]
    assert calls["forceMode"][0] < on[0] and off[0] < calls["forceModeStop"][0]
    retract = T_world_base @ pose_to_T(robot.calls[7][2][0])
    assert retract[2, 3] == pytest.approx(0.86 + result.rise_m + 0.03, abs=5e-4)  # 3 cm up
    assert not nr_sim.running


def test_a_seized_fastener_ends_in_a_stall_with_everything_stopped(
    fast_spec, nr_sim, nutrunner, seated
):
    robot, state = seated
    fastener = ThreadedFastener(breakaway_nm=20.0, seized=True)
    state["fastener"] = fastener
    nr_sim.engage(fastener)
    with make_arm(fast_spec, robot) as arm:
        result = unscrew(arm, nutrunner, T_WORLD_FASTENER, thread_length_m=0.01, rpm=400)
    assert result.outcome == "stalled"
    assert result.rise_m == pytest.approx(0.0, abs=1e-4)
    assert nutrunner.status().fault == "STALL" and not nr_sim.running
    assert robot.names().count("forceModeStop") == 1 and robot.names().count("moveL") == 2


def test_nothing_under_the_socket_never_starts_the_motor(fast_spec, nr_sim, nutrunner, seated):
    robot, state = seated  # no fastener: the TCP sinks without meeting anything
    with make_arm(fast_spec, robot) as arm:
        result = unscrew(arm, nutrunner, T_WORLD_FASTENER, thread_length_m=0.01)
    assert result.outcome == "no_contact"
    assert not any(running for _, running in nr_sim.motor_log)
    assert len(result.current) == 0


def test_a_fastener_target_outside_the_envelope_moves_nothing(fast_spec, nutrunner, seated):
    robot, _ = seated
    with make_arm(fast_spec, robot) as arm:
        n = len(robot.calls)
        low = translation(1.05, 0.2, 0.60) @ rot_x(math.pi)
        with pytest.raises(WorkspaceViolation):
            unscrew(arm, nutrunner, low, thread_length_m=0.01)
        assert len(robot.calls) == n


def test_arm_moves_the_real_gantry_for_joint_zero(fast_spec, gantry_sim):
    host, port = gantry_sim.address
    robot = rtde_double.RobotState(fast_spec, fast_spec.q_home(), None)
    with SocketGantry(fast_spec, Endpoint(host=host, port=port)) as gantry:
        gantry.move_to(1.05)
        with make_arm(fast_spec, robot, gantry_position_m=None, gantry=gantry) as arm:
            q = fast_spec.q_home().copy()
            q[0] = 1.25
            arm.move_to_joints(q)
            assert gantry_sim.true_position_m == pytest.approx(1.25)
            assert arm.joint_positions()[0] == pytest.approx(1.25, abs=1e-3)
            # a gantry-only segment, then an arm-only one
            t = np.array([0.0, 0.1, 0.6])
            traj = np.tile(arm.joint_positions(), (3, 1))
            traj[1:, 0] = [1.35, 1.35]
            traj[2, 6] += 0.2
            arm.execute_trajectory(JointTrajectory(t, traj))
            assert gantry_sim.true_position_m == pytest.approx(1.35)
            assert robot.q[6] == pytest.approx(traj[2, 6])
