"""The one force-mode unscrew routine (`rapid.skills.unscrew.unscrew`), the job's, on real drivers:

- the UR16e driver (through its RTDE test double) with the real nut-runner driver against the
  tool-board simulator over loopback sockets, whose fastener backs out as the motor turns it;
- the twin's arm with the real nut-runner driver and the coupling that seats the simulator's
  socket on the world's fasteners.

Both on the wall clock (`CellClock(simulated=False)`): the routine waits for real samples.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from rapid.cell.spec import CellSpec, DevicesSpec, Endpoint
from rapid.devices.nutrunner import SocketNutRunner
from rapid.devices.ur16e import UR16eArm, pose_to_T
from rapid.errors import WorkspaceViolation
from rapid.geometry import rot_x, translation
from rapid.kinematics.gantry import GantryIK
from rapid.skills.cell import Cell
from rapid.skills.clock import CellClock
from rapid.skills.results import Signature
from rapid.skills.unscrew import UnscrewParams, unscrew
from rapid.twin.arm import TwinArm
from rapid.twin.coupling import NutRunnerCoupling
from rapid.twin.simulators.fastener_load import ThreadedFastener
from rapid.twin.simulators.nutrunner_server import NutRunnerSimServer
from rapid.twin.world import NominalPart, PartState, World, WorldConfig

_spec = importlib.util.spec_from_file_location(
    "devices_rtde_double", Path(__file__).parents[2] / "unit" / "devices" / "rtde_double.py"
)
rtde_double = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rtde_double)

APPROACH_M = 0.01
T_WORLD_FASTENER = translation(1.05, 0.20, 0.86) @ rot_x(math.pi)  # on the cover, socket down
T_WORLD_ABOVE = T_WORLD_FASTENER @ translation(0.0, 0.0, -APPROACH_M)
SLOW = dict(approach_speed_m_s=0.05, retract_m=0.03, retract_speed_m_s=0.05)


@pytest.fixture
def spec() -> CellSpec:
    return CellSpec(devices=DevicesSpec(timeout_s=0.5))


@pytest.fixture
def nr_sim(spec):
    with NutRunnerSimServer(spec, port=0, seed=1) as sim:
        yield sim


def _nutrunner(spec, sim) -> SocketNutRunner:
    host, port = sim.address
    return SocketNutRunner(spec, Endpoint(host=host, port=port), udp_port=0, watchdog_s=0.3)


def _free_start(spec) -> np.ndarray:
    """A configuration 3 cm above the approach pose from which the straight approach is free in
    the collision model (from home the line folds the forearm onto the tool, and the cell
    refuses it)."""
    from rapid.motion.collision import CollisionModel
    from rapid.motion.transfer import CellMotion

    motion = CellMotion(spec, CollisionModel(spec, parts_collide=False))
    T = T_WORLD_ABOVE @ translation(0.0, 0.0, -0.03)
    q_home = spec.q_home()
    res = GantryIK(spec, gantry_offsets_m=(0.0,)).solve(T, q_home)
    for i in motion.order(res, q_home):
        if motion.config_ok(res.q[i]) and motion.line_ok(res.q[i], T_WORLD_ABOVE):
            return res.q[i]
    raise AssertionError("no free start above the fastener")


# ---- the UR16e (RTDE double) and the socket nut-runner --------------------------------------
@pytest.fixture
def ur_cell(spec, nr_sim):
    """A robot whose socket meets the fastener 1 cm below the approach pose and rides up with it;
    `state["fastener"]` is what the simulator's motor turns (None: nothing under the socket)."""
    state = {"fastener": None}

    def contact_depth():
        f = state["fastener"]
        return math.inf if f is None else APPROACH_M - f.axial_travel_m

    robot = rtde_double.RobotState(spec, _free_start(spec), contact_depth)
    arm = UR16eArm(spec, rtde_factory=rtde_double.make_factory(robot), gantry_position_m=1.05)
    nr = _nutrunner(spec, nr_sim)
    cell = Cell(spec=spec, arm=arm, nutrunner=nr, clock=CellClock(simulated=False)).connect()
    yield cell, robot, state
    cell.close()


def test_a_fastener_backs_out_with_the_socket_riding_it_in_the_research_sequence(ur_cell, nr_sim):
    cell, robot, state = ur_cell
    fastener = ThreadedFastener(breakaway_nm=15.0, thread_length_m=0.004, pitch_m=0.001)
    state["fastener"] = fastener
    nr_sim.engage(fastener)
    result = unscrew(cell, T_WORLD_ABOVE, params=UnscrewParams(duty=0.8), **SLOW)
    assert result.signature == Signature.REMOVED, result.events
    assert result.profile.breakaway and result.profile.free_spin
    assert fastener.axial_travel_m >= 0.9 * 0.004
    assert result.rise_m == pytest.approx(fastener.axial_travel_m, abs=0.0006)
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
    ]
    calls = {c[1]: c for c in robot.calls}
    T_world_base = cell.spec.T_world_gantry(1.05) @ cell.spec.T_gantry_urbase()
    above = T_world_base @ pose_to_T(robot.calls[3][2][0])
    assert np.allclose(above[:3, 3], [1.05, 0.20, 0.87], atol=1e-9)  # 1 cm above, along -z
    assert calls["forceMode"][2][1] == [0, 0, 1, 0, 0, 0]
    assert calls["forceMode"][2][2] == [0.0, 0.0, cell.spec.safety.contact_force_n, 0, 0, 0]
    # the motor ran only in force mode, after contact, and stopped before force mode ended
    on = [t for t, running in nr_sim.motor_log if running]
    off = [t for t, running in nr_sim.motor_log if not running and t > on[0]]
    assert calls["forceMode"][0] < on[0] and off[0] < calls["forceModeStop"][0]
    retract = T_world_base @ pose_to_T(robot.calls[7][2][0])
    assert retract[2, 3] == pytest.approx(0.86 + result.rise_m + 0.03, abs=5e-4)  # 3 cm up
    assert not nr_sim.running
    assert cell.clock.breakdown["unscrew"] > 0.5  # the routine waited for the real samples


def test_a_seized_fastener_stalls_everything_stops_and_the_latch_is_reset(ur_cell, nr_sim):
    cell, robot, state = ur_cell
    fastener = ThreadedFastener(breakaway_nm=20.0, seized=True)
    state["fastener"] = fastener
    nr_sim.engage(fastener)
    result = unscrew(cell, T_WORLD_ABOVE, params=UnscrewParams(duty=0.7), **SLOW)
    assert result.signature == Signature.STALL and result.fault == "STALL"
    assert result.rise_m == pytest.approx(0.0, abs=1e-4)
    assert cell.nutrunner.status().fault is None and not nr_sim.running  # ready for a retry
    assert robot.names().count("forceModeStop") == 1 and robot.names().count("moveL") == 2


def test_nothing_under_the_socket_never_starts_the_motor(ur_cell, nr_sim):
    cell, _robot, _state = ur_cell  # no fastener: the TCP sinks without meeting anything
    result = unscrew(cell, T_WORLD_ABOVE, **SLOW)
    assert result.signature == Signature.NO_ENGAGEMENT and result.profile is None
    assert result.contact_depth_m is None and "no contact" in result.events
    assert not any(running for _, running in nr_sim.motor_log)


def test_an_approach_outside_the_envelope_moves_nothing(ur_cell):
    cell, robot, _ = ur_cell
    n = len(robot.calls)
    low = translation(1.05, 0.2, 0.60) @ rot_x(math.pi)
    with pytest.raises(WorkspaceViolation):
        unscrew(cell, low)
    assert len(robot.calls) == n


# ---- the twin's arm and the socket nut-runner ------------------------------------------------
def _world(spec, state: PartState | None = None) -> World:
    T = np.eye(4)
    T[:3, 3] = (0.25, 0.3, 0.16)
    states = {"n1": state} if state else {}
    return World(
        spec, [NominalPart("n1", "nut", T)], seed=0, config=WorldConfig.exact(states=states)
    )


def _start_pose(world) -> np.ndarray:
    """3 cm above the nut, the socket pointing down: where the approach starts (the hover)."""
    T_fastener = world.ground_truth().parts["n1"].T_world_seat @ rot_x(math.pi)
    return T_fastener @ translation(0.0, 0.0, -0.03)


def _on_twin(spec, world, params: UnscrewParams, **kw):
    part = world.ground_truth().parts["n1"]
    T_fastener = part.T_world_seat @ rot_x(math.pi)
    T_above = T_fastener @ translation(0.0, 0.0, -APPROACH_M)
    T_start = _start_pose(world)
    with NutRunnerSimServer(spec, port=0, seed=1) as sim:
        arm = TwinArm(spec, world)
        cell = Cell(
            spec=spec, arm=arm, nutrunner=_nutrunner(spec, sim), clock=CellClock(simulated=False)
        ).connect()
        try:
            with NutRunnerCoupling(spec, world, sim) as coupling:
                arm.move_to_joints(GantryIK(spec).solve(T_start, world.q).best)
                result = unscrew(cell, T_above, params=params, **SLOW, **kw)
                result.events.append(arm.T_world_tcp())  # where the routine left the TCP
        finally:
            cell.close()
    return result, coupling


def test_the_retract_backs_up_the_approach_line_to_the_hover_it_came_from(spec):
    # a nut backed out lifts the socket ~12 mm: `retract_m` from there ends above the hover,
    # where no task check looked; with `T_retract` the TCP ends on the hover itself
    world = _world(spec)
    T_hover = _start_pose(world)
    result, _ = _on_twin(spec, world, UnscrewParams(), T_retract=T_hover)
    assert result.signature == Signature.REMOVED, result.events
    np.testing.assert_allclose(result.events[-1][:3, 3], T_hover[:3, 3], atol=1e-4)
    world = _world(spec)
    result, _ = _on_twin(spec, world, UnscrewParams())  # retract_m = 3 cm, the hover's height
    assert result.signature == Signature.REMOVED
    above = float(result.events[-1][2, 3] - T_hover[2, 3])
    assert above > 0.005, above  # without it: higher than the hover, by the nut's rise


def test_on_the_twin_a_fastened_nut_backs_out(spec):
    world = _world(spec)
    result, coupling = _on_twin(spec, world, UnscrewParams())
    assert result.signature == Signature.REMOVED, result.events
    assert result.contact_depth_m == pytest.approx(0.010, abs=5e-4)  # on the nut, not the stud
    assert result.current.current_a.max() > 2 * np.median(result.current.current_a)  # break-away
    nut = world.ground_truth().parts["n1"]
    assert nut.free  # run out to free spin (the twin's own test, to float precision)
    assert coupling.history[0] == "n1"


def test_on_the_twin_a_seized_nut_stalls_and_stays(spec):
    world = _world(spec, PartState.SEIZED)
    result, _ = _on_twin(spec, world, UnscrewParams())
    assert result.signature == Signature.STALL, result.events
    assert result.rise_m < 0.001
    truth = world.ground_truth()
    assert truth.parts["n1"].state == PartState.SEIZED and truth.parts["n1"].turns_out == 0.0


def test_on_the_twin_a_missing_nut_finds_nothing_to_engage(spec):
    world = _world(spec, PartState.MISSING)
    result, coupling = _on_twin(spec, world, UnscrewParams())
    # the socket finds the bare stud (2 mm lower than a nut's top) and spins free over it
    assert result.signature == Signature.NO_ENGAGEMENT, result.events
    assert coupling.history in ([], [None])
    assert world.ground_truth().parts["n1"].state == PartState.MISSING
