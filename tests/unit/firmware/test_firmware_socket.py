"""The firmware's main loop on the host (shimmed `machine` / `network` / `utime`, real sockets),
driven by the real `SocketNutRunner` driver; and its replies compared with the simulator's."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from firmware_shims import Hardware, install, uninstall

from rapid.cell.spec import CellSpec, DevicesSpec, Endpoint
from rapid.devices.nutrunner import SocketNutRunner
from rapid.errors import DeviceFault
from rapid.twin.simulators.fastener_load import ThreadedFastener
from rapid.twin.simulators.motor_model import NutRunnerModel
from rapid.twin.simulators.nutrunner_server import NutRunnerSimServer

FIRMWARE_DIR = Path(__file__).resolve().parents[3] / "firmware" / "nutrunner"
SPEC = CellSpec(devices=DevicesSpec(timeout_s=0.3))


def wait_for(predicate, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class Board:
    """The firmware `App` polled on a thread, as `main.py`'s loop would."""

    def __init__(self, main_module, hw: Hardware):
        self.hw = hw
        self.app = main_module.App(host="127.0.0.1", port=0)
        self.port = self.app.server.getsockname()[1]
        self._stop = threading.Event()
        self.errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        try:
            while not self._stop.is_set():
                self.app.poll()
                time.sleep(0.001)
        except BaseException as exc:  # a crash must fail the test, not vanish
            self.errors.append(exc)

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.app.running = False
        self.app.ctl.motor_off()
        self.app._drop_client()
        self.app.server.close()
        self.app.udp.close()
        assert not self.errors, self.errors


@pytest.fixture
def board(monkeypatch):
    hw = install(monkeypatch, FIRMWARE_DIR, Hardware(model=NutRunnerModel(seed=3)))
    spec = importlib.util.spec_from_file_location("nutrunner_fw_main", FIRMWARE_DIR / "main.py")
    main = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(main)
    b = Board(main, hw)
    yield b
    b.close()
    uninstall()


@pytest.fixture
def driver(board):
    nr = SocketNutRunner(
        SPEC, Endpoint(host="127.0.0.1", port=board.port), udp_port=0, watchdog_s=0.3
    )
    yield nr
    nr.disconnect()


def test_boot_leaves_the_motor_off_and_arms_the_hardware_watchdog(board):
    assert not board.hw.motor_on()
    assert board.hw.pins[27] == 0 and board.hw.pwm_u16[28] == 0
    assert board.hw.wdt_timeout_ms == 2000
    assert wait_for(lambda: len(board.hw.wdt_feeds) > 20, 1.0)
    gaps = np.diff(board.hw.wdt_feeds)
    assert gaps.max() < 0.5  # fed far more often than its 2 s timeout


def test_real_driver_runs_a_fastener_out_through_the_firmware(board, driver):
    fastener = ThreadedFastener(breakaway_nm=15.0, thread_length_m=0.004, pitch_m=0.001)
    board.hw.model.engage(fastener)
    driver.connect()
    assert driver.firmware == "0.1.0"
    t0 = time.monotonic()
    driver.run("ccw", duty=0.6)
    assert board.hw.motor_on() and board.hw.pins[29] == 1
    assert board.hw.pwm_u16[28] == int(0.6 * 65535)
    assert wait_for(lambda: fastener.removed, 3.0)
    # the free-spin current once the rotor has run up (the board's latest sample)
    assert wait_for(lambda: abs(driver.status().current_a - 1.2) <= 0.3, 3.0)
    status = driver.status()
    assert status.running and status.current_a == pytest.approx(1.2, abs=0.3)
    driver.stop()
    assert not board.hw.motor_on()
    trace = driver.current(since_s=t0 - 0.05)
    assert len(trace) > 100
    assert trace.current_a.max() > 8.0  # in-rush and break-away seen through the ADC
    assert driver.malformed_datagrams == 0


def test_seized_fastener_trips_the_firmware_stall_detection(board, driver):
    board.hw.model.engage(ThreadedFastener(breakaway_nm=20.0, seized=True))
    driver.connect()
    driver.run("ccw", duty=0.5)
    assert wait_for(lambda: driver.status().fault == "STALL", 2.0)
    assert not board.hw.motor_on()
    with pytest.raises(DeviceFault, match="STALL"):
        driver.run("ccw", duty=0.5)


def test_firmware_stops_the_motor_when_the_host_falls_silent(board):
    nr = SocketNutRunner(
        SPEC,
        Endpoint(host="127.0.0.1", port=board.port),
        udp_port=0,
        watchdog_s=0.2,
        keepalive=False,
    )
    nr.connect()
    try:
        nr.run("ccw", duty=0.4)
        assert board.hw.motor_on()
        assert wait_for(lambda: not board.hw.motor_on(), 1.0)
        assert board.app.ctl.fault == "WATCHDOG"
    finally:
        nr.disconnect()


def test_firmware_stops_the_motor_when_the_controller_vanishes(board, driver):
    driver.connect()
    driver.run("ccw", duty=0.4)
    driver._halt.set()
    driver._client.close()  # no STOP: the host just disappears
    assert wait_for(lambda: not board.hw.motor_on(), 0.5)


def test_long_and_binary_lines_do_not_break_the_firmware(board):
    with socket.create_connection(("127.0.0.1", board.port), timeout=1.0) as s:
        f = s.makefile("rb")
        s.sendall(b"A" * 300 + b"\nPI\xffNG\nPING\n")
        assert f.readline().startswith(b"ERR SYNTAX line too long")
        assert f.readline().startswith(b"ERR SYNTAX byte 0xff")
        assert f.readline() == b"OK PING\n"


PARITY_SCRIPT = [
    b"ID",
    b"PING",
    b"STATUS",
    b"DIR CCW",
    b"DUTY 0.25",
    b"DUTY 2",
    b"DUTY abc",
    b"ENABLE 1",
    b"DIR CW",
    b"WATCHDOG 5",
    b"WATCHDOG 400",
    b"STREAM 0 100",
    b"STREAM 99999999",
    b"ENABLE 7",
    b"STOP",
    b"DIR CW",
    b"RESET",
    b"FOO bar",
    b"STATUS extra",
    b"",
    b"stop",
]


def _replies(port: int) -> list[list[str]]:
    out = []
    with socket.create_connection(("127.0.0.1", port), timeout=1.0) as s:
        f = s.makefile("rb")
        for line in PARITY_SCRIPT:
            s.sendall(line + b"\n")
            if not line.strip():
                continue
            words = f.readline().decode().split()
            # compare the status shape without the values that depend on time and noise
            keep = [w.split("=")[0] if w.startswith(("i=", "t=", "fw=")) else w for w in words[:8]]
            out.append(keep if words[0] == "OK" else words[:2])
    return out


def test_firmware_and_simulator_answer_the_same_way(board):
    firmware = _replies(board.port)
    with NutRunnerSimServer(SPEC, port=0) as sim:
        simulated = _replies(sim.address[1])
    assert firmware == simulated
