"""The firmware's protocol and safety logic (`nr_protocol.Controller`) on the host, with a recording
motor and a hand-driven millisecond clock."""

from __future__ import annotations

from pathlib import Path

import pytest
from firmware_shims import install, uninstall

FIRMWARE_DIR = Path(__file__).resolve().parents[3] / "firmware" / "nutrunner"


class Motor:
    def __init__(self):
        self.calls = []

    def set(self, run, loosen, duty):
        self.calls.append((run, loosen, duty))

    @property
    def state(self):
        return self.calls[-1]


def ticks_diff(a, b):
    return a - b


@pytest.fixture
def fw(monkeypatch):
    install(monkeypatch, FIRMWARE_DIR)
    import nr_config
    import nr_protocol

    yield nr_protocol, nr_config
    uninstall()


@pytest.fixture
def ctl(fw):
    nr_protocol, _ = fw
    motor = Motor()
    c = nr_protocol.Controller(motor, ticks_diff)
    c.connected(0)
    return c


def say(c, line: bytes, now: int = 0) -> str:
    return c.handle(line, now)


def test_motor_is_off_from_construction(fw):
    nr_protocol, _ = fw
    m = Motor()
    nr_protocol.Controller(m, ticks_diff)
    assert m.calls == [(False, False, 0.0)]


def test_run_sequence_drives_the_motor(ctl):
    assert say(ctl, b"DIR CCW") == "OK DIR CCW"
    assert say(ctl, b"duty 0.6") == "OK DUTY 0.600"
    assert ctl.motor.state == (False, True, 0.0)  # not enabled yet
    assert say(ctl, b"ENABLE 1\r") == "OK ENABLE 1"
    assert ctl.motor.state == (True, True, 0.6)
    assert say(ctl, b"STATUS", 1234).startswith(
        "OK STATUS en=1 dir=CCW duty=0.600 run=1 i=0.000 fault=NONE wd=500 t=1234"
    )
    assert say(ctl, b"STOP") == "OK STOP"
    assert ctl.motor.state[0] is False


@pytest.mark.parametrize(
    "line, reply",
    [
        (b"", None),
        (b"   ", None),
        (b"FLY", "ERR UNKNOWN"),
        (b"DUTY", "ERR SYNTAX"),
        (b"DUTY 1.5", "ERR RANGE"),
        (b"DUTY -0.1", "ERR RANGE"),
        (b"DUTY 1e-1", "ERR SYNTAX"),
        (b"DUTY nan", "ERR SYNTAX"),
        (b"DUTY .", "ERR SYNTAX"),
        (b"DUTY 0.5 0.5", "ERR SYNTAX"),
        (b"ENABLE 2", "ERR SYNTAX"),
        (b"DIR UP", "ERR SYNTAX"),
        (b"WATCHDOG 10", "ERR RANGE"),
        (b"WATCHDOG 20000", "ERR RANGE"),
        (b"WATCHDOG -5", "ERR SYNTAX"),
        (b"STREAM 70000", "ERR RANGE"),
        (b"STREAM 5031 10", "ERR RANGE"),
        (b"STREAM x", "ERR SYNTAX"),
        (b"PI\xffNG", "ERR SYNTAX byte 0xff at position 2"),
        (b"PING\x00", "ERR SYNTAX byte 0x00 at position 4"),
    ],
)
def test_hostile_lines_are_refused_and_change_nothing(ctl, line, reply):
    before = (
        ctl.enabled,
        ctl.direction,
        ctl.duty,
        ctl.wd_ms,
        ctl.stream_port,
        len(ctl.motor.calls),
    )
    out = say(ctl, line)
    if reply is None:
        assert out is None
    else:
        assert out.startswith(reply)
    after = (ctl.enabled, ctl.direction, ctl.duty, ctl.wd_ms, ctl.stream_port, len(ctl.motor.calls))
    assert after == before


def test_watchdog_stops_the_motor_after_host_silence(ctl):
    say(ctl, b"WATCHDOG 200", 0)
    say(ctl, b"DUTY 0.5", 0)
    say(ctl, b"ENABLE 1", 10)
    ctl.check(150)
    say(ctl, b"PING", 150)  # fed
    ctl.check(349)
    assert ctl.running()
    ctl.check(351)
    assert not ctl.running() and ctl.fault == "WATCHDOG"
    assert ctl.motor.state[0] is False
    assert say(ctl, b"ENABLE 1", 360).startswith("ERR FAULT WATCHDOG")
    assert say(ctl, b"RESET", 370) == "OK RESET"
    assert say(ctl, b"ENABLE 1", 380) == "OK ENABLE 1"
    assert not ctl.running()  # the trip also zeroed the duty: nothing restarts by itself
    say(ctl, b"DUTY 0.5", 390)
    assert ctl.running()


def test_watchdog_ignores_an_idle_motor(ctl):
    ctl.check(10_000)
    assert ctl.fault is None


def test_stall_needs_high_current_for_the_stall_time(ctl, fw):
    _, cfg = fw
    say(ctl, b"DUTY 0.5")
    say(ctl, b"ENABLE 1")
    high = cfg.STALL_FRACTION * cfg.STALL_CURRENT_A * 0.5 + 0.1
    for t in range(0, cfg.STALL_TIME_MS, 2):
        ctl.sample(t, high)
    ctl.sample(cfg.STALL_TIME_MS - 1, high - 1.0)  # one dip resets the timer
    for t in range(cfg.STALL_TIME_MS, 2 * cfg.STALL_TIME_MS - 2, 2):
        ctl.sample(t, high)
    assert ctl.running()
    ctl.sample(2 * cfg.STALL_TIME_MS + 2, high)
    assert ctl.fault == "STALL" and not ctl.running()


def test_reversing_a_running_motor_is_refused(ctl):
    say(ctl, b"DIR CW")
    say(ctl, b"DUTY 0.3")
    say(ctl, b"ENABLE 1")
    assert say(ctl, b"DIR CCW").startswith("ERR BUSY")
    assert ctl.direction == "CW"
    assert say(ctl, b"DIR CW") == "OK DIR CW"


def test_disconnect_stops_the_motor_and_the_stream(ctl):
    say(ctl, b"STREAM 5031 250")
    say(ctl, b"WATCHDOG 1000")
    say(ctl, b"DUTY 0.3")
    say(ctl, b"ENABLE 1")
    ctl.disconnected()
    assert not ctl.running() and ctl.stream_port == 0 and ctl.wd_ms == 500
    assert ctl.fault is None


def test_stream_datagram_layout(fw):
    import struct

    import nr_stream

    from rapid.devices.nutrunner import parse_datagram

    s = nr_stream.Streamer()
    s.set_rate(100)
    assert s.add(10, 1.5, 3) is None
    data = s.add(10_010, -0.002, 3)
    dg = parse_datagram(data)
    assert (dg.seq, dg.t_us, dg.dt_us, dg.flags) == (0, 10, 10_000, 3)
    assert dg.current_a == (1.5, -0.002)
    assert len(data) == 18 + 4 and data[:4] == b"RNI1"
    assert struct.unpack_from("<I", data, 4)[0] == 0
    big = nr_stream.pack(1, 2**33 + 5, 2000, 0, [40000, -40000])
    assert parse_datagram(big).t_us == 5 and parse_datagram(big).current_a == (32.767, -32.768)


ALLOWED_IMPORTS = {
    "machine",
    "network",
    "usocket",
    "utime",
    "struct",
    "nr_board",
    "nr_config",
    "nr_protocol",
    "nr_stream",
}


@pytest.mark.parametrize("path", sorted(FIRMWARE_DIR.glob("*.py")), ids=lambda p: p.name)
def test_firmware_sticks_to_what_micropython_offers(path):
    import ast

    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        where = f"{path.name}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            assert set(names) <= ALLOWED_IMPORTS, f"{where}: imports {names}"
        assert not isinstance(node, ast.AnnAssign | ast.NamedExpr | ast.JoinedStr), where
        if isinstance(node, ast.FunctionDef):
            args = node.args.args + node.args.kwonlyargs
            assert node.returns is None and all(a.annotation is None for a in args), where
