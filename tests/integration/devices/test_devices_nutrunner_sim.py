"""The real nut-runner driver against the tool-board simulator over TCP + UDP, through every
injected fault; the motor never keeps running once its controller is gone."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from rapid.devices.interfaces import Direction
from rapid.errors import (
    DeviceError,
    DeviceFault,
    DeviceTimeoutError,
    ProtocolError,
    ValidationError,
    WorkspaceViolation,
)
from rapid.twin.simulators.fastener_load import ThreadedFastener
from rapid.twin.simulators.nutrunner_server import STALL_TIME_S

TIMEOUT_S = 0.25


def wait_for(predicate, timeout_s: float = 2.0, period_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return predicate()


def test_removing_a_fastener_gives_the_physical_current_profile(nutrunner, nr_sim):
    p = nr_sim.model.params
    duty, breakaway = 0.5, 15.0
    fastener = ThreadedFastener(breakaway_nm=breakaway, thread_length_m=0.006, pitch_m=0.001)
    nr_sim.engage(fastener)
    t0 = time.monotonic()
    nutrunner.run(Direction.loosen(), duty=duty)
    assert wait_for(lambda: fastener.removed, 3.0)
    t_out = time.monotonic()

    def free_spin_seen() -> bool:  # 0.15 s of free spin once it is out, in the buffer
        tr = nutrunner.current(since_s=t_out)
        return len(tr) > 0 and tr.t_s[-1] - t_out >= 0.15

    assert wait_for(free_spin_seen, 3.0)
    nutrunner.stop()
    trace = nutrunner.current(since_s=t0 - 0.05)
    assert len(trace) > 100 and nutrunner.lost_samples == 0
    assert np.all(np.diff(trace.t_s) > 0)
    i = trace.current_a
    on = int(np.argmax(i > 3 * p.no_load_current_a))  # the motor starts
    t0 = trace.t_s[on]
    t = trace.t_s - t0
    # in-rush: the rotor starts at rest, so the first samples draw about the stall current
    inrush = i[(t >= 0) & (t < 0.01)].max()
    assert 0.5 * duty * p.stall_current_a <= inrush <= 1.05 * duty * p.stall_current_a
    # rise on engagement to the break-away peak (the rotor's inertia supplies part of it)
    quasi_static = (breakaway + p.friction_nm) / p.k_t
    after_inrush = (t > 0.02) & (t < t_out - t0)
    k_peak = int(np.argmax(np.where(after_inrush, i, -1.0)))
    assert 0.7 * quasi_static <= i[k_peak] <= 1.05 * quasi_static
    trough = i[(t > 0.0) & (t < t[k_peak])][-int(0.03 * 500) :].min()  # before the wind-up
    assert i[k_peak] > 1.2 * trough
    assert fastener.peak_torque_nm == pytest.approx(breakaway, rel=0.05)
    # run-out: after the peak the current falls, ending near no-load as the thread runs out
    late = (t > t_out - t0 - 0.08) & (t < t_out - t0 - 0.02)
    assert np.median(i[late]) < 0.5 * i[k_peak]
    # free spin at the no-load current once it is out
    free = (t > t_out - t0 + 0.05) & (t < t_out - t0 + 0.14)
    assert np.median(i[free]) == pytest.approx(p.no_load_current_a, abs=0.25)
    assert fastener.axial_travel_m == pytest.approx(0.006)
    status = nutrunner.status()
    assert not status.running and status.fault is None


def test_seized_fastener_stalls_and_latches_until_reset(nutrunner, nr_sim):
    nr_sim.engage(ThreadedFastener(breakaway_nm=25.0, seized=True))
    t0 = time.monotonic()
    nutrunner.run("ccw", duty=0.5)
    assert wait_for(lambda: nutrunner.status().fault == "STALL", 2.0)
    assert time.monotonic() - t0 >= STALL_TIME_S
    assert not nr_sim.running
    stall_i = nr_sim.model.params.stall_current_a * 0.5

    def peak() -> float:
        return float(nutrunner.current(since_s=t0).current_a.max())

    # the stream's last datagrams may still be on their way on a busy machine: wait for them
    wait_for(lambda: peak() >= 0.95 * stall_i, 2.0)
    assert peak() == pytest.approx(stall_i, rel=0.05)
    with pytest.raises(DeviceFault, match=r"STALL.*reset\(\)"):
        nutrunner.run("ccw", duty=0.5)
    nutrunner.reset()
    nr_sim.disengage()
    nutrunner.run("ccw", duty=0.5)
    assert nutrunner.status().running


def test_injected_motor_stall_is_detected(nutrunner, nr_sim):
    nutrunner.run("cw", rpm=400)
    assert wait_for(lambda: nr_sim.running, 2.0)
    nr_sim.faults.add("stall")
    assert wait_for(lambda: nutrunner.status().fault == "STALL", 2.0)
    assert not nr_sim.running


def test_free_spin_draws_the_no_load_current(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=1.0)
    max_rpm = nr_sim.spec.tool.max_rpm
    assert wait_for(lambda: nr_sim.model.rpm >= 0.98 * max_rpm, 3.0)  # spun up
    since = time.monotonic()
    assert wait_for(lambda: len(nutrunner.current(since_s=since)) >= 50, 3.0)
    trace = nutrunner.current(since_s=since)
    assert np.median(trace.current_a) == pytest.approx(
        nr_sim.model.params.no_load_current_a, abs=0.2
    )
    assert nr_sim.model.rpm == pytest.approx(nr_sim.spec.tool.max_rpm, rel=0.02)


def test_keepalive_holds_the_watchdog_off(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=0.3)
    time.sleep(2.5 * nutrunner.watchdog_s)
    assert nr_sim.running and nr_sim.fault is None


def test_host_falling_silent_trips_the_watchdog(make_nutrunner, nr_sim):
    nr = make_nutrunner(keepalive=False).connect()
    nr.run("ccw", duty=0.3)
    t0 = time.monotonic()
    assert wait_for(lambda: not nr_sim.running, 2.0)
    assert time.monotonic() - t0 == pytest.approx(nr.watchdog_s, abs=0.1)
    assert nr_sim.fault == "WATCHDOG"
    assert nr.status().fault == "WATCHDOG"


def test_controller_disappearing_stops_the_motor(make_nutrunner, nr_sim):
    nr = make_nutrunner().connect()
    nr.run("ccw", duty=0.5)
    assert nr_sim.running
    nr._halt.set()  # the host process dies: no STOP, the socket just closes
    nr._client.close()
    assert wait_for(lambda: not nr_sim.running, 0.5)
    assert nr_sim.fault is None  # a disconnect stops it; nothing to reset


def test_dropped_connection_during_start_restarts_the_whole_sequence(nutrunner, nr_sim):
    nr_sim.faults.add("drop", "DUTY")
    epoch = nutrunner._client.epoch
    nutrunner.run("ccw", duty=0.4)
    assert nutrunner._client.epoch == epoch + 1
    s = nutrunner.status()
    assert s.running and s.duty == pytest.approx(0.4) and s.direction is Direction.CCW
    # the stream was set up again on the new connection
    since = time.monotonic()
    assert wait_for(lambda: len(nutrunner.current(since_s=since)) > 10, 1.0)


def test_dropped_connection_while_running_stops_the_motor(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=0.4)
    nr_sim.drop_all()
    assert wait_for(lambda: not nr_sim.running, 0.5)
    # the driver reconnects, and says the motor's run ended under it (never a quiet "stopped")
    with pytest.raises(DeviceError, match="lost while the motor ran"):
        nutrunner.status()
    nutrunner.stop()
    assert not nutrunner.status().running  # the board reports it stopped


def test_delayed_reply_times_out_and_the_motor_stops(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=0.4)
    nr_sim.faults.add("delay", "STATUS", delay_s=TIMEOUT_S + 0.3)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError):
        nutrunner.status()
    assert time.monotonic() - t0 < TIMEOUT_S + 0.15
    # the driver dropped the connection, so the board stopped the motor
    assert wait_for(lambda: not nr_sim.running, 0.5)
    with pytest.raises(DeviceError, match="lost while the motor ran"):
        nutrunner.status()
    nutrunner.stop()
    assert not nutrunner.status().running


def test_malformed_reply_is_a_protocol_error_and_stops_the_motor(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=0.4)
    nr_sim.faults.add("malformed", "STATUS")
    with pytest.raises(ProtocolError):
        nutrunner.status()
    assert wait_for(lambda: not nr_sim.running, 0.5)
    with pytest.raises(DeviceError, match="lost while the motor ran"):
        nutrunner.status()
    nutrunner.stop()
    assert nutrunner.status().fault is None


def test_malformed_datagram_is_counted_and_the_stream_goes_on(nutrunner, nr_sim):
    assert wait_for(lambda: len(nutrunner.current()) > 0, 1.0)
    nr_sim.faults.add("malformed", "UDP", count=3)
    assert wait_for(lambda: nutrunner.malformed_datagrams >= 3, 2.0)
    since = time.monotonic()
    assert wait_for(lambda: len(nutrunner.current(since_s=since)) > 20, 1.0)
    assert nutrunner.malformed_datagrams == 3
    assert nutrunner.lost_samples > 0  # the three replaced blocks show as a gap in seq


def test_reversing_while_running_is_refused(nutrunner, nr_sim):
    nutrunner.run("ccw", duty=0.4)
    with pytest.raises(DeviceError, match="BUSY"):
        nutrunner.run("cw", duty=0.4)
    assert nr_sim.direction == "CCW" and nr_sim.running
    nutrunner.stop()
    nutrunner.run("cw", duty=0.4)
    assert nr_sim.direction == "CW"


@pytest.mark.parametrize(
    "kw, error",
    [
        ({"duty": 1.01}, WorkspaceViolation),
        ({"duty": -0.1}, WorkspaceViolation),
        ({"duty": float("nan")}, WorkspaceViolation),
        ({"rpm": 801.0}, WorkspaceViolation),
        ({"rpm": 0.0}, WorkspaceViolation),
        ({}, ValidationError),
        ({"duty": 0.5, "rpm": 100.0}, ValidationError),
    ],
)
def test_bad_speeds_are_refused_before_anything_is_sent(nutrunner, nr_sim, kw, error):
    before = nr_sim.requests
    with pytest.raises(error):
        nutrunner.run("ccw", **kw)
    with pytest.raises(ValidationError, match="direction"):
        nutrunner.run("sideways", duty=0.5)
    assert nr_sim.requests - before <= 1  # at most a keep-alive PING
    assert not nr_sim.running


def test_second_controller_takes_over_and_stops_the_motor(make_nutrunner, nr_sim):
    first = make_nutrunner().connect()
    first.run("ccw", duty=0.5)
    second = make_nutrunner().connect()
    assert not nr_sim.running
    second.run("cw", duty=0.2)
    assert nr_sim.running and nr_sim.direction == "CW"


def test_leaving_the_block_stops_the_motor(make_nutrunner, nr_sim):
    with pytest.raises(RuntimeError), make_nutrunner() as nr:
        nr.run("ccw", duty=0.5)
        raise RuntimeError("abort")
    assert not nr_sim.running and not nr.is_connected


def test_board_vanishing_is_a_clear_error_without_hanging(make_nutrunner, nr_sim):
    nr = make_nutrunner().connect()
    nr_sim.close()
    t0 = time.monotonic()
    with pytest.raises(DeviceError):
        nr.status()
    assert time.monotonic() - t0 < 2 * TIMEOUT_S + 0.5


def test_busy_udp_port_is_a_clear_error(fast_spec, nr_sim):
    from rapid.cell.spec import Endpoint
    from rapid.devices.nutrunner import SocketNutRunner

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        host, port = nr_sim.address
        nr = SocketNutRunner(
            fast_spec, Endpoint(host=host, port=port), udp_port=taken.getsockname()[1]
        )
        with pytest.raises(DeviceError, match="UDP port"):
            nr.connect()
