"""`SocketNutRunner`: the driver for the nut-runner tool board (docs/protocols/nutrunner.md).

TCP commands through `LineClient`; the motor-current stream arrives as UDP datagrams on a receiver
thread into a `CurrentBuffer`; a keep-alive thread feeds the board's watchdog. The same driver talks
to the firmware on the real board and to the simulator. Samples are stamped on `clock` (the host's
monotonic clock; a simulated cell passes its own): the board's own sample times, mapped to it by
the smallest observed receive-minus-board offset.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import ClassVar

from rapid.cell.spec import CellSpec, Endpoint
from rapid.devices.host_clock import MONOTONIC, HostClock
from rapid.devices.interfaces import CurrentBuffer, Direction, NutRunner, NutRunnerStatus
from rapid.devices.line_client import LineClient
from rapid.errors import DeviceError, DeviceFault, ProtocolError, ValidationError

__all__ = ["SocketNutRunner", "Datagram", "parse_datagram", "PROTOCOL_VERSION"]

PROTOCOL_VERSION = "1"
_MAGIC = b"RNI1"
_HEADER = struct.Struct("<4sIIHHBB")
_MAX_SAMPLES = 200


@dataclass(frozen=True)
class Datagram:
    """One decoded stream datagram: first sample index, board time of the first sample [us, u32],
    sample period [us], flags, currents [A]."""

    seq: int
    t_us: int
    dt_us: int
    flags: int
    current_a: tuple[float, ...]


def parse_datagram(data: bytes) -> Datagram:
    """Decode a stream datagram; `ProtocolError` names the field at fault."""
    if len(data) < _HEADER.size:
        raise ProtocolError(f"datagram of {len(data)} bytes is shorter than its header")
    magic, seq, t_us, dt_us, n, flags, _ = _HEADER.unpack_from(data)
    if magic != _MAGIC:
        raise ProtocolError(f"datagram magic {magic!r} is not {_MAGIC!r}")
    if not 1 <= n <= _MAX_SAMPLES:
        raise ProtocolError(f"datagram sample count n = {n} is outside [1, {_MAX_SAMPLES}]")
    if dt_us == 0:
        raise ProtocolError("datagram sample period dt_us is 0")
    if len(data) != _HEADER.size + 2 * n:
        raise ProtocolError(
            f"datagram length {len(data)} does not match n = {n} ({_HEADER.size + 2 * n} expected)"
        )
    samples = struct.unpack_from(f"<{n}h", data, _HEADER.size)
    return Datagram(seq, t_us, dt_us, flags, tuple(s / 1000.0 for s in samples))


def _local_ip_towards(host: str) -> str:
    """The local interface address used to reach `host`."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((host, 9))
            return s.getsockname()[0]
        except OSError:
            return "0.0.0.0"


class SocketNutRunner(NutRunner):
    """The tool board at `endpoint` (default `spec.devices.nutrunner`).

    udp_port: where this host receives the current stream (default
    `spec.devices.nutrunner_udp_port`; 0 picks a free port). watchdog_s: the board's host-silence
    timeout. keepalive: a thread sends `PING` every `watchdog_s / 4` (off: the owner calls
    `heartbeat()`, as a simulated cell does on its own clock, or a test of the watchdog).
    clock: what the samples are stamped on.
    """

    supports_reset: ClassVar[bool] = True

    def __init__(
        self,
        spec: CellSpec | None = None,
        endpoint: Endpoint | None = None,
        *,
        udp_port: int | None = None,
        watchdog_s: float = 0.5,
        stream_hz: int = 500,
        keepalive: bool = True,
        clock: HostClock = MONOTONIC,
    ) -> None:
        super().__init__(spec)
        self.clock = clock
        self._received = threading.Condition()
        ep = endpoint if endpoint is not None else self.spec.devices.nutrunner
        if not 0.05 <= watchdog_s <= 10.0:
            raise ValidationError(f"must be in [0.05, 10] s, got {watchdog_s}", path="watchdog_s")
        if not 50 <= stream_hz <= 2000:
            raise ValidationError(f"must be in [50, 2000] Hz, got {stream_hz}", path="stream_hz")
        self._client = LineClient(
            "nut-runner", ep.host, ep.port, self.spec.devices.timeout_s, on_open=self._on_open
        )
        self.udp_port = self.spec.devices.nutrunner_udp_port if udp_port is None else udp_port
        self.watchdog_s = watchdog_s
        self.stream_hz = stream_hz
        self.keepalive = keepalive
        self.firmware = ""
        self.malformed_datagrams = 0
        self.lost_samples = 0
        self._buffer = CurrentBuffer()
        self._udp: socket.socket | None = None
        self._board_ip = ""
        self._threads: list[threading.Thread] = []
        self._halt = threading.Event()
        self._reset_on_open = False
        self._offset: float | None = None
        self._last_raw_t: int | None = None
        self._wraps = 0
        self._next_seq: int | None = None
        self._last_t = -math.inf
        self._motor_epoch: int | None = None
        """The connection epoch the motor was started on (None: not commanded on)."""

    @property
    def endpoint(self) -> tuple[str, int]:
        return self._client.host, self._client.port

    # ---- lifecycle -----------------------------------------------------------------------------
    def _connect(self) -> None:
        host = self._client.host
        try:
            self._board_ip = socket.gethostbyname(host)
        except OSError as exc:
            raise DeviceError(f"cannot resolve the nut-runner host {host!r}: {exc}") from None
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            udp.bind((_local_ip_towards(self._board_ip), self.udp_port))
        except OSError as exc:
            udp.close()
            raise DeviceError(
                f"cannot receive the current stream on UDP port {self.udp_port}: {exc.strerror}"
                " (devices.nutrunner_udp_port in cell.toml, or 0 for any free port)"
            ) from None
        udp.settimeout(0.05)
        self._udp = udp
        self._reset_on_open = True
        try:
            self._client.open()
        except BaseException:
            self._udp.close()
            self._udp = None
            raise
        self._halt.clear()
        self._threads = [threading.Thread(target=self._receive, name="nut-runner-udp", daemon=True)]
        if self.keepalive:
            self._threads.append(
                threading.Thread(target=self._keep_alive, name="nut-runner-keepalive", daemon=True)
            )
        for t in self._threads:
            t.start()

    def _on_open(self) -> None:
        """On every (re)connection: identify the board and set the session up again."""
        reply = self._client.request("ID", retry=False)
        fields = reply.fields
        if fields.get("proto") != PROTOCOL_VERSION:
            raise ProtocolError(
                f"nut-runner speaks protocol {fields.get('proto')!r}; this driver needs "
                f"{PROTOCOL_VERSION!r} (update the firmware)"
            )
        self.firmware = fields.get("fw", "")
        self._client.request("STOP", retry=False)
        if self._reset_on_open:
            self._client.request("RESET", retry=False)
            self._reset_on_open = False
        self._client.request(f"WATCHDOG {int(round(self.watchdog_s * 1000))}", retry=False)
        assert self._udp is not None
        port = self._udp.getsockname()[1]
        self._client.request(f"STREAM {port} {self.stream_hz}", retry=False)

    def _disconnect(self) -> None:
        self._halt.set()
        self._motor_epoch = None
        try:
            if self._client.is_open:
                self._client.request("STOP", retry=False)
                self._client.request("STREAM 0", retry=False)
        except DeviceError:
            pass
        finally:
            self._client.close()
            for t in self._threads:
                t.join(timeout=1.0)
            self._threads = []
            if self._udp is not None:
                self._udp.close()
                self._udp = None

    # ---- commands ------------------------------------------------------------------------------
    def _run(self, direction: Direction, duty: float) -> None:
        word = "CCW" if direction is Direction.CCW else "CW"
        for _ in range(2):
            epoch = self._client.epoch
            try:
                self._client.request(f"DIR {word}")
                self._client.request(f"DUTY {duty:.3f}")
                self._client.request("ENABLE 1")
            except DeviceFault as exc:
                raise DeviceFault(f"{exc}; call reset() once the cause is fixed") from None
            if self._client.epoch == epoch:
                self._motor_epoch = epoch
                return
        raise DeviceError("the nut-runner connection dropped twice while starting the motor")

    def _stop(self) -> None:
        self._motor_epoch = None
        self._client.request("STOP")

    def _check_motor_session(self) -> None:
        """A connection re-opened while the motor was commanded on: the board stopped the motor
        when the old one ended, so what follows is no run of the motor (its current would read as
        a free or finished fastener). Raises `DeviceError` until `stop()`."""
        if self._motor_epoch is not None and self._client.epoch != self._motor_epoch:
            raise DeviceError(
                f"the connection to the nut-runner at {self._client.host}:{self._client.port} "
                "was lost while the motor ran; the board stopped the motor"
            )

    def _reset(self) -> None:
        # `reset()` (the interface's capability): the protocol's fault-clear command `RESET`
        # clears a latched `STALL` / `WATCHDOG` and leaves the motor off
        self._client.request("RESET")

    def heartbeat(self) -> None:
        """Feed the board's watchdog now (what the keep-alive thread does every quarter)."""
        with self._client._lock:
            if self._client.is_open:
                with contextlib.suppress(DeviceError):
                    self._client.request("PING", retry=False)

    def wait_for_samples(self, seq_end: int, timeout_s: float = 2.0) -> bool:
        """Block until every sample before the board's sample index `seq_end` has arrived (or was
        counted lost behind a later datagram); False after `timeout_s` of real time."""
        if seq_end <= 0:
            return True
        deadline = time.monotonic() + timeout_s
        with self._received:
            while self._next_seq is None or self._next_seq < seq_end:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._received.wait(remaining)
        return True

    def _status(self) -> NutRunnerStatus:
        self._check_motor_session()
        f = self._client.request("STATUS").fields
        self._check_motor_session()
        try:
            duty = float(f["duty"])
            current = float(f["i"])
            en, run, d, fault = f["en"], f["run"], f["dir"], f["fault"]
        except (KeyError, ValueError) as exc:
            self._client.close()
            raise ProtocolError(f"nut-runner STATUS reply is malformed ({exc}): {f}") from None
        if en not in ("0", "1") or run not in ("0", "1") or d not in ("CW", "CCW"):
            raise ProtocolError(f"nut-runner STATUS reply has bad flags: {f}")
        if not (math.isfinite(duty) and math.isfinite(current)):
            raise ProtocolError(f"nut-runner STATUS reply has non-finite numbers: {f}")
        return NutRunnerStatus(
            enabled=en == "1",
            running=run == "1",
            direction=Direction(d.lower()),
            duty=duty,
            current_a=current,
            fault=None if fault == "NONE" else fault,
        )

    def _current_buffer(self) -> CurrentBuffer:
        return self._buffer

    # ---- threads -------------------------------------------------------------------------------
    def _keep_alive(self) -> None:
        period = self.watchdog_s / 4.0
        while not self._halt.wait(period):
            # a closed connection: the next user call reconnects; the board stopped the motor
            self.heartbeat()

    def _receive(self) -> None:
        udp = self._udp
        assert udp is not None
        while not self._halt.is_set():
            try:
                data, addr = udp.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            t_recv = self.clock.now()
            if addr[0] != self._board_ip:
                continue
            try:
                dg = parse_datagram(data)
            except ProtocolError:
                self.malformed_datagrams += 1
                continue
            self._ingest(dg, t_recv)

    def _ingest(self, dg: Datagram, t_recv: float) -> None:
        if self._last_raw_t is not None and dg.t_us < self._last_raw_t - (1 << 31):
            self._wraps += 1
        self._last_raw_t = dg.t_us
        t0 = (self._wraps * (1 << 32) + dg.t_us) * 1e-6
        dt = dg.dt_us * 1e-6
        n = len(dg.current_a)
        offset = t_recv - (t0 + (n - 1) * dt)
        self._offset = offset if self._offset is None else min(self._offset, offset)
        if self._next_seq is not None and dg.seq > self._next_seq:
            self.lost_samples += dg.seq - self._next_seq
        base = t0 + self._offset
        rows = []
        for k, i in enumerate(dg.current_a):
            # the offset estimate only falls; keep the host times strictly increasing meanwhile
            t = max(base + k * dt, self._last_t + 1e-6)
            self._last_t = t
            rows.append((t, i, dg.seq + k))
        self._buffer.extend(rows)
        with self._received:  # only once the samples are in the buffer (wait_for_samples)
            self._next_seq = dg.seq + n
            self._received.notify_all()
