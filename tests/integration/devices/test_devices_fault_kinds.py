"""The simulators' fault kinds the fault campaign injects (docs/protocols/faults.md), on real
sockets: an encoder jump and a stall armed mid-move stop that move and latch; a nut-runner whose
connection is lost while its motor runs is an error, never a quiet reconnect; and the device guard
of the main job stops every device on the first fault and refuses motion afterwards."""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from rapid.devices.interfaces import Direction
from rapid.errors import DeviceError, DeviceFault, ValidationError, WorkspaceViolation
from rapid.skills.clock import CellClock
from rapid.skills.control import StopRequested
from rapid.skills.device_guard import DeviceFaultStop, DeviceGuard
from rapid.twin.simulators.faults import FaultKind, parse_fault


def _until(cond, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.005)


def test_parse_fault_reads_a_jump_and_refuses_non_finite_values():
    f = parse_fault("jump:0.02")
    assert f.kind is FaultKind.JUMP and f.jump_m == pytest.approx(0.02)
    assert parse_fault("jump").jump_m == pytest.approx(0.05)
    for text in ("delay:nan", "stall:inf", "jump:0", "delay:1e308", "jump:-1e9", "dropx9999999"):
        with pytest.raises(ValidationError):
            parse_fault(text)


def test_encoder_jump_mid_move_stops_the_axis_and_latches_encoder(gantry, gantry_sim):
    gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: gantry.status().moving)
    gantry_sim.faults.add("jump", jump_m=0.05)
    with pytest.raises(DeviceFault, match="ENCODER"):
        gantry.wait_until_idle()
    true_m = gantry_sim.true_position_m
    s = gantry.status()
    assert s.fault == "ENCODER" and not s.moving
    assert s.position_m == pytest.approx(true_m + 0.05, abs=2e-3)  # the reading jumped
    assert true_m < 1.7  # stopped at once, far from the target
    with pytest.raises(DeviceFault, match="ENCODER"):
        gantry.move_to(1.0)
    gantry.reset()
    assert gantry.status().position_m == pytest.approx(true_m, abs=2e-3)


def test_stall_armed_mid_move_stops_that_move(gantry, gantry_sim):
    gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: gantry.status().moving)
    gantry_sim.faults.add("stall", after_m=0.01)
    with pytest.raises(DeviceFault, match="STALL"):
        gantry.wait_until_idle()
    assert gantry_sim.true_position_m < 1.7
    assert gantry_sim.axis.fault == "STALL"


def test_nutrunner_connection_lost_while_the_motor_runs_is_an_error(nutrunner, nr_sim):
    nutrunner.run(Direction.CCW, duty=0.5)
    _until(lambda: nr_sim.running)
    nr_sim.drop_all()  # a cable pull: the board stops the motor
    with pytest.raises(DeviceError, match="lost while the motor ran"):
        nutrunner.status()
    assert not nr_sim.running
    nutrunner.stop()  # the caller acknowledges: the next reads are the board's again
    assert nutrunner.status().running is False


def _cell(gantry, nutrunner) -> SimpleNamespace:
    return SimpleNamespace(arm=None, gantry=gantry, nutrunner=nutrunner, extras={},
                           clock=CellClock(simulated=True))  # fmt: skip


def test_device_guard_stops_every_device_and_refuses_motion_after_a_fault(
    gantry, gantry_sim, nutrunner, nr_sim
):
    cell = _cell(gantry, nutrunner)
    guard = DeviceGuard.install(cell)
    cell.nutrunner.run(Direction.CCW, duty=0.5)
    cell.gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: nr_sim.running and gantry_sim.axis.moving)
    gantry_sim.faults.add("malformed")
    with pytest.raises(DeviceFaultStop) as err:
        cell.gantry.status()
    fault = err.value.fault
    assert fault.device == "gantry" and fault.call == "status"
    assert fault.endpoint == f"{gantry_sim.address[0]}:{gantry_sim.address[1]}"
    assert "gantry at" in fault.message and "paused" in fault.message
    assert not nr_sim.running  # the motor was switched off
    _until(lambda: not gantry_sim.axis.moving)  # the carriage braked to rest
    sent = len(gantry_sim.commands), len(nr_sim.commands)
    for call in (lambda: cell.gantry.move_to(1.0), lambda: cell.gantry.home(),
                 lambda: cell.nutrunner.run(Direction.CCW, duty=0.5)):  # fmt: skip
        with pytest.raises(DeviceFaultStop):
            call()
    assert (len(gantry_sim.commands), len(nr_sim.commands)) == sent  # nothing reached them
    assert guard.refused == ["gantry.move_to", "gantry.home", "nut-runner.run"]
    cell.gantry.stop()  # stops still pass
    assert guard.fault is fault  # one fault, the first


def test_device_guard_lets_refusals_pass_without_tripping(gantry, nutrunner):
    cell = _cell(gantry, nutrunner)
    guard = DeviceGuard.install(cell)
    with pytest.raises(WorkspaceViolation):
        cell.gantry.move_to(99.0)
    assert not guard.tripped
    with pytest.raises(ValueError, match="already guarded"):
        DeviceGuard.install(cell)


def test_a_property_that_talks_to_the_device_trips_the_guard_too(gantry, gantry_sim, nutrunner):
    cell = _cell(gantry, nutrunner)
    guard = DeviceGuard.install(cell)
    gantry_sim.faults.add("malformed", "STATUS")
    with pytest.raises(DeviceFaultStop, match="gantry at"):
        cell.gantry.position_m  # noqa: B018 - the property asks the controller for STATUS
    assert guard.fault is not None and guard.fault.call == "position_m"


def test_a_move_cut_short_by_a_disconnect_is_an_error_of_wait_until_idle(gantry, gantry_sim):
    gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: gantry_sim.true_position_m > 0.55)
    gantry_sim.drop_all()  # a cable pull: the controller brakes the move of the closed connection
    with pytest.raises(DeviceError, match="before reaching 1.800 m"):
        gantry.wait_until_idle()  # the driver reconnects, and says the move did not arrive
    assert gantry_sim.true_position_m < 1.7
    gantry.move_to(1.0)  # a new move is the driver's again
    assert gantry.wait_until_idle().position_m == pytest.approx(1.0, abs=1e-3)


def test_a_move_stopped_on_purpose_is_no_error(gantry, gantry_sim):
    gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: gantry_sim.true_position_m > 0.55)
    gantry.stop()
    assert gantry.wait_until_idle().position_m < 1.7


def test_a_device_error_during_the_operators_stop_is_a_stop_not_a_fault(gantry, gantry_sim):
    stopping = False
    cell = _cell(gantry, None)
    guard = DeviceGuard.install(cell, stopped=lambda: stopping)
    cell.gantry.move_to(1.8, speed_m_s=0.5, wait=False)
    _until(lambda: gantry_sim.true_position_m > 0.55)
    stopping = True  # the operator's stop: the motion in progress ends early
    gantry_sim.drop_all()
    with pytest.raises(StopRequested, match="stopped") as err:
        cell.gantry.wait_until_idle()
    assert not isinstance(err.value, DeviceFaultStop) and isinstance(
        err.value.__cause__, DeviceError
    )
    assert not guard.tripped  # nothing to resume from: the run ends stopped
