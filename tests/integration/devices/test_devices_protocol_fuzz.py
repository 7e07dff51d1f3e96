"""Protocol fuzzing: random and truncated frames never crash a simulator or a driver.

Simulators get random byte streams and must keep answering every line with `OK`/`ERR` and keep
serving; drivers get random and truncated replies and datagrams and must either parse them or raise
a `RapidError` (never another exception) within their timeout."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rapid.cell.spec import CellSpec, DevicesSpec, Endpoint
from rapid.devices.gantry import SocketGantry
from rapid.devices.nutrunner import SocketNutRunner, parse_datagram
from rapid.errors import ProtocolError, RapidError
from rapid.twin.simulators.gantry_server import GantrySimServer
from rapid.twin.simulators.nutrunner_server import NutRunnerSimServer, pack_datagram

FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
SPEC = CellSpec(devices=DevicesSpec(timeout_s=0.1))

WORDS = [
    b"PING",
    b"STATUS",
    b"MOVE",
    b"SPEED",
    b"HOME",
    b"STOP",
    b"RESET",
    b"LIMITS",
    b"ID",
    b"ENABLE",
    b"DIR",
    b"DUTY",
    b"WATCHDOG",
    b"STREAM",
    b"CCW",
    b"1",
    b"0.5",
    b"-3",
    b"9e9",
    b"nan",
    b"\xff",
    b"\x00",
    b"\r",
    b" ",
    b"\n",
]
frames = st.lists(
    st.one_of(st.binary(max_size=160), st.lists(st.sampled_from(WORDS), max_size=8).map(b" ".join)),
    max_size=6,
).map(b"\n".join)


def _still_answers(address, payload: bytes) -> None:
    with socket.create_connection(address, timeout=2.0) as s:
        s.sendall(payload + b"\nPING\n")
        f = s.makefile("rb")
        while True:
            line = f.readline()
            assert line, "the simulator closed the connection"
            assert line.startswith((b"OK ", b"ERR ")), line
            if line == b"OK PING\n":
                return


@pytest.fixture(scope="module")
def sims():
    with GantrySimServer(SPEC, port=0) as g, NutRunnerSimServer(SPEC, port=0) as n:
        yield g, n


@FUZZ
@given(payload=frames)
def test_simulators_survive_random_frames(sims, payload):
    for sim in sims:
        _still_answers(sim.address, payload)


class ScriptedDevice:
    """A TCP device that answers known commands properly and `STATUS` with a fuzzed payload."""

    def __init__(self, replies: dict[bytes, bytes]):
        self.replies = replies
        self.status_reply = b"OK STATUS\n"
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.settimeout(0.05)
        self.port = self.listener.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn):
        conn.settimeout(0.05)
        buf = b""
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    word = line.split(b" ")[0]
                    reply = self.status_reply if word == b"STATUS" else self.replies.get(word)
                    if reply is None:
                        reply = b"OK " + word + b"\n"
                    if reply == b"<close>":
                        return
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return

    def close(self):
        self._stop.set()
        self.listener.close()


GOOD_GANTRY_STATUS = (
    b"OK STATUS pos=1050.000 target=1050.000 vel=0.000 moving=0 homed=1 fault=NONE\n"
)
GOOD_NR_STATUS = b"OK STATUS en=1 dir=CCW duty=0.500 run=1 i=1.234 fault=NONE wd=300 t=123\n"


def mutated(good: bytes):
    return st.one_of(
        st.integers(0, len(good)).map(lambda k: good[:k]),  # truncated
        st.tuples(st.integers(0, len(good) - 1), st.integers(0, 255)).map(
            lambda kb: good[: kb[0]] + bytes([kb[1]]) + good[kb[0] + 1 :]
        ),  # one byte changed
        st.binary(max_size=300),  # noise
        st.binary(max_size=40).map(lambda b: good[:-1] + b + b"\n"),  # junk fields
        st.just(b"<close>"),
        st.just(b"A" * 400),
    )


@pytest.fixture(scope="module")
def gantry_device():
    dev = ScriptedDevice(
        {
            b"LIMITS": b"OK LIMITS travel=2100.000 vmax=1000.000 amax=1000.000 res=1.000\n",
        }
    )
    yield dev
    dev.close()


@pytest.fixture(scope="module")
def nr_device():
    dev = ScriptedDevice(
        {
            b"ID": b"OK ID model=rapid-nutrunner fw=x proto=1\n",
            b"WATCHDOG": b"OK WATCHDOG 300\n",
            b"STREAM": b"OK STREAM 1 500\n",
        }
    )
    yield dev
    dev.close()


def _bounded(call):
    t0 = time.monotonic()
    with contextlib.suppress(RapidError):
        call()
    assert time.monotonic() - t0 < 1.0  # one timeout (plus a reconnect), never a hang


@FUZZ
@given(reply=mutated(GOOD_GANTRY_STATUS))
def test_gantry_driver_survives_random_and_truncated_replies(gantry_device, reply):
    gantry_device.status_reply = reply
    g = SocketGantry(SPEC, Endpoint(host="127.0.0.1", port=gantry_device.port))
    try:
        g.connect()
        _bounded(g.status)
        gantry_device.status_reply = GOOD_GANTRY_STATUS
        assert g.status().position_m == pytest.approx(1.05)  # and it recovers
    finally:
        g.disconnect()


@FUZZ
@given(reply=mutated(GOOD_NR_STATUS))
def test_nutrunner_driver_survives_random_and_truncated_replies(nr_device, reply):
    nr_device.status_reply = reply
    nr = SocketNutRunner(
        SPEC, Endpoint(host="127.0.0.1", port=nr_device.port), udp_port=0, keepalive=False
    )
    try:
        nr.connect()
        _bounded(nr.status)
        nr_device.status_reply = GOOD_NR_STATUS
        assert nr.status().current_a == pytest.approx(1.234)
    finally:
        nr.disconnect()


GOOD_DATAGRAM = pack_datagram(7, 1000, 2000, 3, [100, -200, 300])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(data=mutated(GOOD_DATAGRAM))
def test_datagram_parser_accepts_or_names_the_fault(data):
    try:
        dg = parse_datagram(data)
    except ProtocolError as exc:
        assert str(exc)
        return
    assert len(data) == 18 + 2 * len(dg.current_a)
    assert data[:4] == b"RNI1"


def test_driver_survives_a_datagram_flood():
    import random

    rng = random.Random(5)
    with NutRunnerSimServer(SPEC, port=0) as sim:
        host, port = sim.address
        with SocketNutRunner(
            SPEC, Endpoint(host=host, port=port), udp_port=0, watchdog_s=0.3
        ) as nr:
            udp_port = nr._udp.getsockname()[1]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for i in range(300):
                    n = rng.randrange(0, 300)
                    s.sendto(bytes(rng.randrange(256) for _ in range(n)), ("127.0.0.1", udp_port))
                    if i % 25 == 24:  # paced so a busy CI runner's socket buffer does not drop them
                        time.sleep(0.002)
                header = struct.pack("<4sIIHHBB", b"RNI1", 0, 0, 2000, 201, 0, 0)
                s.sendto(header + b"\x00" * 402, ("127.0.0.1", udp_port))  # n too large
            since = time.monotonic()
            deadline = since + 1.0
            while len(nr.current(since_s=since)) < 20 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert len(nr.current(since_s=since)) >= 20  # the real stream still arrives
            deadline = time.monotonic() + 3.0  # the receiver thread may still be draining the junk
            while nr.malformed_datagrams < 290 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert nr.malformed_datagrams >= 290
            assert all(t.is_alive() for t in nr._threads)
