"""The real gantry driver against the gantry simulator over TCP, through every injected fault."""

from __future__ import annotations

import socket
import time

import pytest

from rapid.cell.spec import CellSpec, DevicesSpec, Endpoint, GantrySpec
from rapid.devices.gantry import SocketGantry, trapezoid_time_s
from rapid.errors import (
    DeviceError,
    DeviceFault,
    DeviceNotConnectedError,
    DeviceTimeoutError,
    ProtocolError,
    WorkspaceViolation,
)
from rapid.twin.simulators.gantry_server import GantrySimServer

TIMEOUT_S = 0.25


def raw_exchange(address, *lines: bytes) -> list[str]:
    with socket.create_connection(address, timeout=1.0) as s:
        f = s.makefile("rb")
        out = []
        for line in lines:
            s.sendall(line)
            out.append(f.readline().decode("ascii").strip())
        return out


def test_move_reaches_the_target_in_trapezoid_time(gantry, gantry_sim, fast_spec):
    t0 = time.monotonic()
    gantry.move_to(0.9, speed_m_s=1.5)
    elapsed = time.monotonic() - t0
    expected = trapezoid_time_s(0.4, 1.5, fast_spec.gantry.max_accel_m_s2)
    assert gantry.position_m == pytest.approx(0.9, abs=1e-3)
    assert gantry_sim.true_position_m == pytest.approx(0.9, abs=1e-9)
    assert expected * 0.95 <= elapsed <= expected + 0.3
    status = gantry.status()
    assert not status.moving and status.fault is None and status.target_m == pytest.approx(0.9)


def test_no_wait_move_is_observable_and_speed_stays_under_the_command(gantry, gantry_sim):
    gantry.move_to(1.0, speed_m_s=1.0, wait=False)
    speeds = []
    while True:
        s = gantry.status()
        speeds.append(s.velocity_m_s)
        if not s.moving:
            break
        time.sleep(0.01)
    assert max(speeds) <= 1.0 + 1e-9
    assert max(speeds) > 0.9  # it did cruise
    assert gantry.position_m == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize(
    "position, speed",
    [
        (-0.001, None),
        (2.1001, None),
        (float("nan"), None),
        (float("inf"), None),
        (1.0, 0.0),
        (1.0, -1.0),
        (1.0, 2.5),
        ("1.0x", None),
    ],
)
def test_driver_refuses_out_of_range_targets_without_sending(gantry, gantry_sim, position, speed):
    before = gantry_sim.requests
    with pytest.raises(WorkspaceViolation):
        gantry.move_to(position, speed_m_s=speed)
    assert gantry_sim.requests == before
    assert gantry_sim.true_position_m == pytest.approx(0.5)


def test_simulator_refuses_out_of_range_commands_itself(gantry_sim):
    replies = raw_exchange(
        gantry_sim.address,
        b"MOVE 2100.5\n",
        b"MOVE -1\n",
        b"MOVE 1000 5000\n",
        b"MOVE 1e3\n",
        b"MOVE nan\n",
        b"SPEED 0\n",
        b"move\n",
        b"FLY 3\n",
        b"\xffPING\n",
        b"PING\n",
    )
    assert [r.split()[:2] for r in replies] == [
        ["ERR", "RANGE"],
        ["ERR", "RANGE"],
        ["ERR", "RANGE"],
        ["ERR", "SYNTAX"],
        ["ERR", "SYNTAX"],
        ["ERR", "RANGE"],
        ["ERR", "SYNTAX"],
        ["ERR", "UNKNOWN"],
        ["ERR", "SYNTAX"],
        ["OK", "PING"],
    ]
    assert "2100.500 mm is outside the travel" in replies[0]
    time.sleep(0.05)
    assert gantry_sim.true_position_m == pytest.approx(0.5)  # nothing moved, nothing clamped


def test_controller_refusal_surfaces_as_workspace_violation(fast_spec, gantry_sim):
    # A spec claiming more travel than the controller has: the driver's check passes, the
    # controller's does not. (The driver refuses such a controller at connect; bypass that.)
    wide = fast_spec.model_copy(
        update={"gantry": fast_spec.gantry.model_copy(update={"travel_m": 3.0})}
    )
    host, port = gantry_sim.address
    g = SocketGantry(wide, Endpoint(host=host, port=port))
    with pytest.raises(DeviceError, match="travel is 2.100 m but the cell spec says 3.000 m"):
        g.connect()
    g._client.on_open = None
    g.connect()
    with pytest.raises(WorkspaceViolation, match="refused 'MOVE 2500.000"):
        g.move_to(2.5)
    g.disconnect()


def test_dropped_connection_is_reopened_and_the_request_resent(gantry, gantry_sim):
    gantry_sim.faults.add("drop", "STATUS")
    epoch = gantry._client.epoch
    assert gantry.status().position_m == pytest.approx(0.5)
    assert gantry._client.epoch == epoch + 1
    gantry_sim.faults.add("drop", "MOVE")
    gantry.move_to(0.6)
    assert gantry_sim.true_position_m == pytest.approx(0.6)


def test_connection_dropping_twice_raises_then_recovers(gantry, gantry_sim):
    gantry_sim.faults.add("drop", "STATUS", count=2)
    with pytest.raises(DeviceError, match="lost during 'STATUS'.*retried once"):
        gantry.status()
    assert gantry.status().fault is None


def test_delayed_reply_times_out_and_a_late_reply_is_never_misread(gantry, gantry_sim):
    gantry_sim.faults.add("delay", "STATUS", delay_s=TIMEOUT_S + 0.3)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match="did not answer 'STATUS' within 0.25 s"):
        gantry.status()
    assert time.monotonic() - t0 < TIMEOUT_S + 0.15
    # the late STATUS reply must not be taken as the answer to the MOVE
    gantry.move_to(0.7)
    assert gantry.position_m == pytest.approx(0.7, abs=1e-3)


def test_short_delay_is_tolerated(gantry, gantry_sim):
    gantry_sim.faults.add("delay", "STATUS", delay_s=TIMEOUT_S / 3)
    assert gantry.status().position_m == pytest.approx(0.5)


def test_malformed_reply_raises_protocol_error_then_recovers(gantry, gantry_sim):
    gantry_sim.faults.add("malformed", "STATUS")
    with pytest.raises(ProtocolError, match="non-ASCII byte"):
        gantry.status()
    assert gantry.status().position_m == pytest.approx(0.5)


def test_stalled_motor_faults_the_move_and_latches(gantry, gantry_sim):
    gantry_sim.faults.add("stall", after_m=0.1)
    with pytest.raises(DeviceFault, match="STALL"):
        gantry.move_to(1.2)
    stopped_at = gantry_sim.true_position_m
    assert stopped_at == pytest.approx(0.6, abs=0.01)
    time.sleep(0.05)
    assert gantry_sim.true_position_m == stopped_at  # the drive is off
    with pytest.raises(DeviceFault, match="STALL"):
        gantry.move_to(1.2)
    gantry.reset()
    gantry.move_to(1.2)
    assert gantry.position_m == pytest.approx(1.2, abs=1e-3)


def test_encoder_fault_stops_the_axis_and_reports_the_last_reading(gantry, gantry_sim):
    gantry_sim.faults.add("encoder", after_m=0.05)
    with pytest.raises(DeviceFault, match="ENCODER"):
        gantry.move_to(1.0)
    s = gantry.status()
    assert s.fault == "ENCODER" and not s.moving
    assert s.position_m == pytest.approx(0.55, abs=2e-3)
    gantry_sim.faults.add("encoder")  # at once, while idle
    gantry.reset()
    assert gantry.status().fault == "ENCODER"


def test_leaving_the_block_stops_motion(fast_spec, gantry_sim):
    host, port = gantry_sim.address
    with pytest.raises(RuntimeError), SocketGantry(fast_spec, Endpoint(host=host, port=port)) as g:
        g.move_to(2.0, speed_m_s=0.5, wait=False)
        deadline = time.monotonic() + 5
        while gantry_sim.true_position_m < 0.55:  # under way
            assert time.monotonic() < deadline
            time.sleep(0.005)
        raise RuntimeError("operator abort")
    deadline = time.monotonic() + 5
    while gantry_sim.axis.moving:  # it brakes to rest
        assert time.monotonic() < deadline, "the axis never stopped"
        time.sleep(0.005)
    p = gantry_sim.true_position_m
    time.sleep(0.1)
    assert gantry_sim.true_position_m == pytest.approx(p)  # standing still
    assert p < 1.9  # stopped short of the target
    assert not g.is_connected


def test_use_before_connect_says_what_to_do(fast_spec, gantry_sim):
    host, port = gantry_sim.address
    g = SocketGantry(fast_spec, Endpoint(host=host, port=port))
    with pytest.raises(DeviceNotConnectedError, match=r"call connect\(\) first"):
        g.move_to(1.0)
    with pytest.raises(DeviceNotConnectedError):
        _ = g.position_m


def test_unreachable_controller_is_a_clear_error(fast_spec):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    g = SocketGantry(fast_spec, Endpoint(host="127.0.0.1", port=port))
    with pytest.raises(DeviceError, match="cannot reach the gantry.*rapid sim up"):
        g.connect()


def test_controller_vanishing_mid_move_never_hangs(fast_spec):
    sim = GantrySimServer(fast_spec, port=0).start()
    host, port = sim.address
    g = SocketGantry(fast_spec, Endpoint(host=host, port=port)).connect()
    g.move_to(2.0, speed_m_s=0.5, wait=False)
    sim.close()
    t0 = time.monotonic()
    with pytest.raises(DeviceError):
        g.wait_until_idle()
    assert time.monotonic() - t0 < 2 * TIMEOUT_S + 0.5
    g.disconnect()


def test_slow_spec_move_timeout_is_bounded():
    spec = CellSpec(
        gantry=GantrySpec(max_speed_m_s=2.0, max_accel_m_s2=20.0),
        devices=DevicesSpec(timeout_s=0.1),
    )
    with GantrySimServer(spec, port=0) as sim:
        host, port = sim.address
        with SocketGantry(spec, Endpoint(host=host, port=port)) as g:
            sim.faults.add("delay", "STATUS", delay_s=0.3, count=100)
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeoutError):
                g.move_to(0.2)
            assert time.monotonic() - t0 < 1.0
