"""The recording wrappers: same interfaces, same refusals, what passes is recorded on the cell
clock; the timeline's mapping of wall times; the export's bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.devices.interfaces import Arm, Direction, NutRunner
from rapid.errors import RapidError, WorkspaceViolation
from rapid.logs import RunRecorder, recording_path
from rapid.logs.devices import RecordingArm, RecordingNutRunner
from rapid.logs.mcap_log import Timeline


@pytest.fixture
def twin_cell():
    from rapid.plan.templates import ioniq5
    from rapid.run.twin_cell import build_twin_cell

    spec = CellSpec.default()
    cell = build_twin_cell(spec, ioniq5(spec), seed=0, with_camera=False)
    yield cell
    cell.close()


def test_attach_wraps_the_devices_in_their_own_interfaces_and_detach_restores(twin_cell):
    arm, nut = twin_cell.arm, twin_cell.nutrunner
    rec = RunRecorder.attach(twin_cell)
    assert isinstance(twin_cell.arm, RecordingArm) and isinstance(twin_cell.arm, Arm)
    assert isinstance(twin_cell.nutrunner, RecordingNutRunner)
    assert isinstance(twin_cell.nutrunner, NutRunner)
    assert twin_cell.camera is None  # no camera, nothing to wrap
    assert twin_cell.arm.is_connected and twin_cell.arm.inner is arm
    # what an implementation offers beyond the interface is reachable through the wrapper
    assert twin_cell.nutrunner.supports_reset == nut.supports_reset  # the declared capability
    with pytest.raises(ValueError, match="already recorded"):
        RunRecorder.attach(twin_cell)
    rec.detach()
    assert twin_cell.arm is arm and twin_cell.nutrunner is nut


def test_closing_the_recorded_cell_disconnects_the_devices(twin_cell):
    arm, nut = twin_cell.arm, twin_cell.nutrunner
    RunRecorder.attach(twin_cell)
    twin_cell.arm.disconnect()
    assert not arm.is_connected and not twin_cell.arm.is_connected
    twin_cell.arm.connect()  # the wrapper connects them again
    assert arm.is_connected
    twin_cell.close()  # (this also stops the twin's device simulators: no reconnect after it)
    assert not arm.is_connected and not nut.is_connected
    assert not twin_cell.arm.is_connected


def test_a_refused_motion_is_refused_by_the_wrapper_and_nothing_is_recorded(twin_cell):
    rec = RunRecorder.attach(twin_cell)
    q_before = twin_cell.arm.joint_positions()
    n = len(rec.recording.joints_t)
    q_bad = q_before.copy()
    q_bad[0] = twin_cell.spec.gantry.travel_m + 0.5  # beyond the rail
    with pytest.raises(WorkspaceViolation):
        twin_cell.arm.move_to_joints(q_bad)
    np.testing.assert_array_equal(twin_cell.arm.inner.joint_positions(), q_before)
    assert len(rec.recording.joints_t) == n


def test_an_executed_trajectory_is_recorded_from_the_call_on_the_cell_clock(twin_cell):
    from rapid.twin.arm import trapezoid_trajectory

    twin_cell.motion_mode = "direct"  # one synchronised joint move: the trapezoid below
    rec = RunRecorder.attach(twin_cell)
    twin_cell.clock.add(5.0, "operator")
    q0 = twin_cell.arm.joint_positions()
    q1 = q0.copy()
    q1[0] += 0.2
    q1[1] += 0.1
    traj = trapezoid_trajectory(twin_cell.spec, q0, q1, 1.0)
    duration = twin_cell.move_to_joints(q1)
    t = np.array(rec.recording.joints_t)
    q = np.array(rec.recording.joints_q)
    assert t[-1] == pytest.approx(5.0 + duration, abs=1e-9)
    np.testing.assert_allclose(q[-1], q1, atol=1e-12)
    moving = t >= 5.0
    assert np.count_nonzero(moving) == len(traj)  # the start sample, then the trajectory's
    assert np.all(np.diff(t) > 0)


def test_a_linear_move_lasts_its_distance_over_its_speed(twin_cell):
    rec = RunRecorder.attach(twin_cell)
    T = twin_cell.arm.T_world_tcp()
    T[2, 3] += 0.05
    t0 = twin_cell.clock.now()
    twin_cell.move_linear(T, 0.1)
    assert rec.recording.joints_t[-1] == pytest.approx(t0 + 0.5, abs=1e-6)
    assert twin_cell.clock.now() == pytest.approx(t0 + 0.5, abs=1e-9)


def test_current_samples_land_on_the_cell_clock_with_the_duty_in_force(twin_cell):
    rec = RunRecorder.attach(twin_cell)
    nut = twin_cell.nutrunner
    twin_cell.clock.add(3.0, "motion")  # the clock and the tool's own clock now differ
    nut.clear_current()
    nut.run(Direction.loosen(), duty=0.4)
    twin_cell.wait(0.2)
    trace = nut.current()  # the skill's view: the device's own clock, as the interface says
    nut.stop()
    twin_cell.wait(0.1)
    nut.status()
    samples = rec.recording.current
    assert len(trace) == 100 == sum(1 for s in samples if s[3] == 0.4)  # 500 Hz for 0.2 s
    t = np.array([s[0] for s in samples])
    running = t[[s[3] == 0.4 for s in samples]]
    assert running[0] == pytest.approx(3.002, abs=1e-9) and running[-1] == pytest.approx(3.2)
    assert t[-1] == pytest.approx(3.3)
    assert [c[1:] for c in rec.recording.commands] == [("run", "ccw", 0.4), ("stop", "ccw", 0.0)]


def test_timeline_places_wall_times_on_the_cell_clock():
    pairs = ((100.0, 0.0), (101.0, 5.0), (101.5, 9.0))
    twin = Timeline(True, 100.0, 0.0, pairs)
    assert twin.cell_of_wall(99.0) == 0.0  # before the first call: the start
    assert twin.cell_of_wall(101.2) == 5.0  # the last call before it
    assert twin.cell_of_wall(200.0) == 9.0
    real = Timeline(False, 100.0, 2.0, pairs)
    assert real.cell_of_wall(101.25) == pytest.approx(3.25)  # a constant offset
    assert twin.log_ns(5.0) == 105_000_000_000


def test_write_needs_both_store_and_run(twin_cell, tmp_path):
    pytest.importorskip("mcap")
    rec = RunRecorder.attach(twin_cell)
    with pytest.raises(ValueError, match="both store and run_id"):
        rec.write_mcap(tmp_path / "x.mcap", run_id=1)
    path = rec.write_mcap(tmp_path / "x.mcap")
    assert path.exists() and not (tmp_path / "x.mcap.part").exists()


def test_export_refuses_bad_inputs_and_changes_nothing(tmp_path, capsys):
    pytest.importorskip("mcap")
    from rapid.cli import main
    from rapid.logs.mcap_log import export_run_mcap
    from rapid.plan.templates import ioniq5
    from rapid.store.store import Store

    def refused(argv, message):
        assert main(argv) != 0
        assert message in capsys.readouterr().err

    out = str(tmp_path / "o.mcap")
    missing = tmp_path / "nope.sqlite"
    refused(["log", "export", "--store", str(missing), "-o", out], "no such store file")
    assert not missing.exists()  # not created by asking
    db = tmp_path / "rapid.sqlite"
    with Store.open(db) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    refused(["log", "export", "--store", str(db), "-o", out], "has no runs")
    with Store.open(db) as store:
        run_id = store.start_run(actor="test")
    refused(["log", "export", "--store", str(db), "--run", "9", "-o", out], "--run 9: no such run")
    recording_path(db, run_id).write_bytes(b"not an mcap file")
    with Store.open(db) as store, pytest.raises(RapidError, match="that is the run's recording"):
        export_run_mcap(store, run_id, recording_path(db, run_id))
    assert recording_path(db, run_id).read_bytes() == b"not an mcap file"
    assert not (tmp_path / "o.mcap").exists()
    refused(["log", "show", str(recording_path(db, run_id))], "cannot read it as MCAP")
