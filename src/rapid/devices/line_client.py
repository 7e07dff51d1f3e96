"""A request/reply client for the devices' ASCII line protocols (gantry, nut-runner).

One request line, one reply line: `OK <WORD> ...` or `ERR <CODE> <text>`. Every wait is bounded by
`timeout_s`; after a timeout or a malformed reply the socket is closed so a late reply can never be
read as the answer to the next request, and the next request reconnects. A connection dropped by the
device is re-opened once and the (idempotent) request re-sent.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rapid.errors import (
    DeviceError,
    DeviceFault,
    DeviceTimeoutError,
    ProtocolError,
    WorkspaceViolation,
)

__all__ = ["LineClient", "Reply", "MAX_LINE", "parse_fields"]

MAX_LINE = 256
"""Longest reply line accepted [bytes, terminator included]."""


@dataclass(frozen=True)
class Reply:
    """A parsed `OK` reply: `word` (the echoed command word) and the remaining tokens."""

    word: str
    args: tuple[str, ...]

    @property
    def fields(self) -> dict[str, str]:
        return parse_fields(self.args)


def parse_fields(tokens: tuple[str, ...] | list[str]) -> dict[str, str]:
    """`key=value` tokens as a dict; raises `ProtocolError` on a token without `=`."""
    out: dict[str, str] = {}
    for tok in tokens:
        key, sep, value = tok.partition("=")
        if not sep or not key:
            raise ProtocolError(f"expected key=value, got {tok!r}")
        out[key] = value
    return out


class _ConnectionLost(Exception):
    pass


class LineClient:
    """A thread-safe line-protocol client for the device `name` at `host:port`."""

    def __init__(
        self,
        name: str,
        host: str,
        port: int,
        timeout_s: float,
        on_open: Callable[[], None] | None = None,
    ) -> None:
        self.name = name
        self.on_open = on_open
        """Called (holding the lock, socket open) after every (re)connection, before any request;
        it may send requests with `retry=False`. If it raises, the socket is closed."""
        self.host = host
        self.port = port
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.RLock()
        self.epoch = 0
        """Incremented on every (re)connection: a change tells callers the device state may have
        been reset by the device's disconnect handling."""

    # ---- connection ----------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._sock is not None

    @property
    def local_address(self) -> tuple[str, int] | None:
        with self._lock:
            return self._sock.getsockname() if self._sock is not None else None

    def open(self) -> None:
        with self._lock:
            if self._sock is not None:
                return
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
            except TimeoutError:
                raise DeviceTimeoutError(
                    f"{self.name} at {self.host}:{self.port} did not accept a connection within "
                    f"{self.timeout_s:g} s"
                ) from None
            except OSError as exc:
                raise DeviceError(
                    f"cannot reach the {self.name} at {self.host}:{self.port}: {exc.strerror or exc}"
                    " (is it powered and on the network, or is `rapid sim up` running?)"
                ) from None
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self._buf = b""
            self.epoch += 1
            if self.on_open is not None:
                try:
                    self.on_open()
                except BaseException:
                    self.close()
                    raise

    def close(self) -> None:
        with self._lock:
            sock, self._sock = self._sock, None
            self._buf = b""
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()

    # ---- requests ------------------------------------------------------------------------------
    def request(self, line: str, *, retry: bool = True, timeout_s: float | None = None) -> Reply:
        """Send `line`, return its `OK` reply. `ERR` replies raise: `RANGE` -> `WorkspaceViolation`,
        `FAULT`/`BUSY` -> `DeviceFault`/`DeviceError`, others -> `ProtocolError`."""
        word = line.split(" ", 1)[0].upper()
        with self._lock:
            attempts = 2 if retry else 1
            for attempt in range(attempts):
                self.open()
                try:
                    raw = self._exchange(
                        line, timeout_s if timeout_s is not None else self.timeout_s
                    )
                except _ConnectionLost as exc:
                    self.close()
                    if attempt + 1 < attempts:
                        continue
                    raise DeviceError(
                        f"connection to the {self.name} at {self.host}:{self.port} lost during "
                        f"{word!r} ({exc}); retried once"
                        if retry
                        else f"connection to the {self.name} lost during {word!r} ({exc})"
                    ) from None
                except BaseException:
                    self.close()
                    raise
                return self._parse(raw, word, line)
            raise AssertionError("unreachable")

    def _exchange(self, line: str, timeout_s: float) -> bytes:
        assert self._sock is not None
        try:
            self._sock.sendall(line.encode("ascii") + b"\n")
        except OSError as exc:
            raise _ConnectionLost(f"send failed: {exc}") from None
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            if len(self._buf) > MAX_LINE:
                raise ProtocolError(
                    f"{self.name} sent {len(self._buf)} bytes without a line end "
                    f"(starts {self._buf[:40]!r})"
                )
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeoutError(
                    f"the {self.name} did not answer {line.split(' ', 1)[0]!r} within "
                    f"{timeout_s:g} s"
                )
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                raise _ConnectionLost(str(exc)) from None
            if not chunk:
                raise _ConnectionLost("closed by the device")
            self._buf += chunk
        raw, _, self._buf = self._buf.partition(b"\n")
        if len(raw) + 1 > MAX_LINE:
            raise ProtocolError(f"{self.name} reply of {len(raw) + 1} bytes exceeds {MAX_LINE}")
        return raw.rstrip(b"\r")

    def _parse(self, raw: bytes, word: str, line: str) -> Reply:
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError as exc:
            self.close()
            raise ProtocolError(
                f"{self.name} reply to {word!r} has a non-ASCII byte 0x{raw[exc.start]:02x} at "
                f"position {exc.start}: {raw[:60]!r}"
            ) from None
        if not text.isprintable():
            self.close()
            raise ProtocolError(f"{self.name} reply to {word!r} has control bytes: {raw[:60]!r}")
        tokens = text.split()
        if tokens and tokens[0] == "OK":
            if len(tokens) < 2 or tokens[1] != word:
                self.close()
                raise ProtocolError(
                    f"{self.name} answered {word!r} with {text[:60]!r} (expected 'OK {word} ...')"
                )
            return Reply(word, tuple(tokens[2:]))
        if tokens and tokens[0] == "ERR" and len(tokens) >= 2:
            code, message = tokens[1], " ".join(tokens[2:])
            detail = f"the {self.name} refused {line!r}: {code} {message}".rstrip()
            if code == "RANGE":
                raise WorkspaceViolation(detail)
            if code == "FAULT":
                raise DeviceFault(detail)
            if code == "BUSY":
                raise DeviceError(detail)
            raise ProtocolError(detail)
        self.close()
        raise ProtocolError(f"{self.name} answered {word!r} with a malformed line {raw[:60]!r}")
