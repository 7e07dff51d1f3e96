"""The simulators' physical models on their own: the gantry's trapezoid (fake clock) and the
nut-runner's motor against its fastener load."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.devices.gantry import trapezoid_time_s
from rapid.errors import ValidationError
from rapid.twin.simulators.fastener_load import FastenerState, ThreadedFastener
from rapid.twin.simulators.faults import FaultKind, FaultPlan, parse_fault
from rapid.twin.simulators.gantry_model import GantryAxis
from rapid.twin.simulators.motor_model import MotorParams, NutRunnerModel


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def run_profile(axis, clock, dt=0.002, t_max=10.0):
    ts, ps, vs = [], [], []
    while clock.t < t_max:
        clock.t += dt
        axis.advance()
        ts.append(clock.t)
        ps.append(axis.p)
        vs.append(axis.v)
        if not axis.moving:
            break
    return np.array(ts), np.array(ps), np.array(vs)


@pytest.mark.parametrize("distance, speed", [(0.8, 1.0), (0.2, 1.0), (1.5, 0.4)])
def test_gantry_moves_on_a_trapezoid(distance, speed):
    clock = Clock()
    axis = GantryAxis(2.1, 1.0, 1.0, clock=clock, position_m=0.1)
    axis.move(0.1 + distance, speed)
    t, p, v = run_profile(axis, clock)
    assert p[-1] == pytest.approx(0.1 + distance, abs=1e-9)
    assert t[-1] == pytest.approx(trapezoid_time_s(distance, speed, 1.0), abs=0.02)
    assert v.max() == pytest.approx(min(speed, math.sqrt(distance * 1.0)), rel=0.01)
    dv = np.abs(np.diff(v))
    assert np.all(dv[:-1] <= 1.0 * 0.002 + 1e-9)  # never more than amax ...
    assert dv[-1] <= 2 * 1.0 * 0.002  # ... but for the last millimetre-per-second at the target
    assert p.max() <= 0.1 + distance + 1e-9  # no overshoot


def test_gantry_stop_decelerates_at_amax():
    clock = Clock()
    axis = GantryAxis(2.1, 1.0, 1.0, clock=clock)
    axis.move(2.0)
    clock.t = 1.5
    axis.advance()
    p0, v0 = axis.p, axis.v
    axis.stop()
    _, p, _ = run_profile(axis, clock)
    assert p[-1] == pytest.approx(p0 + v0 * v0 / 2.0, abs=2e-3)


def test_gantry_stall_and_encoder_faults_halt_and_latch():
    clock = Clock()
    axis = GantryAxis(2.1, 1.0, 1.0, clock=clock)
    axis.stall_after_m = 0.3
    axis.move(1.0)
    run_profile(axis, clock)
    assert axis.fault == "STALL" and axis.p == pytest.approx(0.3, abs=1e-3) and axis.v == 0.0
    axis.reset()
    axis.encoder_after_m = 0.1
    axis.move(1.0)
    run_profile(axis, clock)
    assert axis.fault == "ENCODER"
    reading = axis.encoder_m()
    axis.p += 0.05  # the carriage drifts; the dead encoder does not see it
    assert axis.encoder_m() == reading


def spin(model, seconds, dt=0.002):
    out = []
    for _ in range(int(seconds / dt)):
        model.advance(dt)
        out.append((model.current_a, model.omega))
    return np.array(out)


def test_no_load_spin_reaches_the_rated_speed_at_the_no_load_current():
    p = MotorParams(sensor_noise_a=0.0)
    m = NutRunnerModel(p)
    m.drive(True, 1.0, True)
    out = spin(m, 0.5)
    assert out[0, 0] > 0.8 * p.stall_current_a  # in-rush from rest
    assert out[-1, 0] == pytest.approx(p.no_load_current_a, rel=1e-3)
    assert m.rpm == pytest.approx(p.no_load_rpm, rel=1e-3)


def test_seized_fastener_draws_the_stall_current_and_does_not_turn():
    p = MotorParams(sensor_noise_a=0.0)
    m = NutRunnerModel(p)
    f = ThreadedFastener(breakaway_nm=100.0, seized=True)
    m.engage(f)
    m.drive(True, 0.5, True)
    out = spin(m, 2.5)  # the motor winds the engagement up until it stalls
    assert out[-1, 0] == pytest.approx(0.5 * p.stall_current_a, rel=1e-3)
    assert abs(out[-1, 1]) < 1e-2 and f.state is FastenerState.HELD and f.turned_rad == 0.0


def test_fastener_breaks_away_runs_out_and_leaves_its_thread():
    f = ThreadedFastener(breakaway_nm=20.0, thread_length_m=0.008, pitch_m=0.00125)
    m = NutRunnerModel(MotorParams(sensor_noise_a=0.0))
    m.engage(f)
    m.drive(True, 0.7, True)
    currents = []
    for _ in range(3000):
        m.advance(0.002)
        currents.append(m.current_a)
        if f.removed:
            break
    assert f.removed and f.axial_travel_m == pytest.approx(0.008)
    assert f.turned_rad == pytest.approx(2 * math.pi * 0.008 / 0.00125, rel=1e-6)
    assert f.peak_torque_nm == pytest.approx(20.0, rel=0.05)
    assert m.load is f and f.torque_nm(m.angle + 1.0, m.omega, 0.002) == 0.0


def test_tightening_a_seated_fastener_stalls():
    f = ThreadedFastener(breakaway_nm=10.0)
    m = NutRunnerModel(MotorParams(sensor_noise_a=0.0))
    m.engage(f)
    m.drive(True, 0.5, False)  # clockwise against a tight fastener
    spin(m, 2.5)
    assert abs(m.omega) < 1e-2 and not f.removed and f.turned_rad == 0.0


@pytest.mark.parametrize(
    "kw, path",
    [
        ({"breakaway_nm": 0.0}, "breakaway_nm"),
        ({"pitch_m": -1.0}, "pitch_m"),
        ({"running_nm": 50.0}, "running_nm"),
        ({"play_rad": math.nan}, "play_rad"),
    ],
)
def test_fastener_parameters_are_validated(kw, path):
    with pytest.raises(ValidationError) as exc:
        ThreadedFastener(**kw)
    assert exc.value.path == path


@pytest.mark.parametrize(
    "text, kind, command, count, delay, after",
    [
        ("drop@STATUS", FaultKind.DROP, "STATUS", 1, 0.0, 0.0),
        ("delay@ping:0.5", FaultKind.DELAY, "PING", 1, 0.5, 0.0),
        ("stall:0.2", FaultKind.STALL, None, 1, 0.0, 0.2),
        ("malformed@UDPx3", FaultKind.MALFORMED, "UDP", 3, 0.0, 0.0),
        ("encoder", FaultKind.ENCODER, None, 1, 0.0, 0.0),
    ],
)
def test_fault_specs_parse(text, kind, command, count, delay, after):
    f = parse_fault(text)
    assert (f.kind, f.command, f.count, f.delay_s, f.after_m) == (
        kind,
        command,
        count,
        delay,
        after,
    )


@pytest.mark.parametrize("text", ["explode", "delay:soon", "drop x0"])
def test_bad_fault_specs_are_refused(text):
    with pytest.raises(ValidationError):
        parse_fault(text)


def test_fault_plan_fires_each_fault_its_count():
    plan = FaultPlan()
    plan.add("drop", "STATUS", count=2)
    assert plan.take((FaultKind.DROP,), "PING") is None
    assert plan.take((FaultKind.DROP,), "STATUS") is not None
    assert plan.take((FaultKind.DELAY,), "STATUS") is None
    assert plan.take((FaultKind.DROP,), "STATUS") is not None
    assert plan.take((FaultKind.DROP,), "STATUS") is None
    assert plan.fired == [(FaultKind.DROP, "STATUS")] * 2
