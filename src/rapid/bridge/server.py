"""`BridgeServer`: the rosbridge v2 protocol over WebSocket (the `websockets` package), in threads.

Safe by default like `rapid mcp --http`: it binds to 127.0.0.1; beyond loopback it refuses to start
without an operator token, which every client then gives (`?token=...` in the URL or
`Authorization: Bearer ...`); a browser page from a foreign Origin is refused, and so is a Host
header that is not the server's (DNS rebinding). Refused handshakes get a JSON body. Frames above
`MAX_WIRE_BYTES` close the connection (1009); below it, frames above the protocol's own limit get a
`status` error and the connection stays. Service calls run beside the receive loop (a long removal
does not stop the topics), at most `MAX_CALLS` at once per client.
"""

from __future__ import annotations

import json
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any
from urllib.parse import urlsplit

from rapid.bridge.frames import MAX_FRAME_BYTES
from rapid.bridge.protocol import BridgeProtocol, ServiceBackend
from rapid.bridge.topics import CellFeed
from rapid.guard import LOOPBACK_ORIGINS, Guard, check_bind

__all__ = ["BridgeServer", "RunControlServices", "DEFAULT_PORT", "MAX_WIRE_BYTES", "MAX_CLIENTS"]

DEFAULT_PORT = 9090
MAX_WIRE_BYTES = 4 * MAX_FRAME_BYTES
MAX_CLIENTS = 32
MAX_CALLS = 4
TICK_S = 0.005


class RunControlServices:
    """The services of a running job (`rapid run --bridge`): its state and pause / resume /
    stop; the job owns the cell, so nothing else is served while it runs."""

    _TYPES = {
        "/run/get_state": "rapid_msgs/srv/GetRunState",
        "/run/pause": "rapid_msgs/srv/Pause",
        "/run/resume": "rapid_msgs/srv/Resume",
        "/run/stop": "rapid_msgs/srv/Stop",
    }

    def __init__(self, control) -> None:
        self.control = control

    def list_services(self) -> list[dict[str, str]]:
        return [{"name": n, "type": t} for n, t in self._TYPES.items()]

    def details(self, name: str) -> dict[str, Any]:
        return {"name": name, "type": self._TYPES.get(name, ""), "request": {}}

    def call(self, name: str, request: dict[str, Any] | str | None = None) -> dict[str, Any]:
        if name not in self._TYPES:
            return {"success": False, "message": f"no service {name!r} while a job runs"}
        if request not in (None, {}, ""):
            return {"success": False, "message": f"{name} takes no request fields"}
        action = name.rsplit("/", 1)[1]
        if action != "get_state":
            getattr(self.control, action)()
        return {
            "success": True,
            "message": "",
            "paused": self.control.paused,
            "stopped": self.control.stopped,
        }


class BridgeServer:
    """Serve `services` and `feed` to rosbridge clients on `ws://host:port`.

    allowed_origins: browser origins allowed besides the loopback ones (e.g. a Foxglove page);
    token: the operator token (required when `host` is beyond loopback).
    """

    def __init__(
        self,
        services: ServiceBackend,
        feed: CellFeed,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        token: str | None = None,
        allowed_origins: list[str] | None = None,
    ) -> None:
        check_bind(host, token, what="the bridge (a robot that moves)")
        self.services = services
        self.feed = feed
        self.host = host
        self.port = port
        self.token = token
        self.allowed_origins = [o.rstrip("/") for o in allowed_origins or []]
        # the cell's one network guard (rapid.guard); a WebSocket cannot set headers from a page,
        # so the token may come as ?token= too
        self.guard = Guard(
            host,
            token=token,
            allowed_origins=[*self.allowed_origins, *LOOPBACK_ORIGINS],
            query_token=True,
        )
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._clients = 0
        self._lock = threading.Lock()
        self.frames_in = 0

    # ---- lifecycle ------------------------------------------------------------------------------
    def start(self) -> BridgeServer:
        from websockets.sync.server import serve

        self._server = serve(
            self._connection,
            self.host,
            self.port,
            process_request=self._guard,
            max_size=MAX_WIRE_BYTES,
            compression=None,
        )
        self.port = self._server.socket.getsockname()[1]
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="rapid-bridge", daemon=True
        )
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def __enter__(self) -> BridgeServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the handshake's guard --------------------------------------------------------------------
    def _refuse(self, connection, status: int, message: str):
        response = connection.respond(
            status, json.dumps({"op": "status", "level": "error", "msg": message}) + "\n"
        )
        response.headers["Content-Type"] = "application/json"
        return response

    def _guard(self, connection, request):
        url = urlsplit(request.path)
        refusal = self.guard.check(request.headers.raw_items(), path=url.path, query=url.query)
        if refusal is not None:
            return self._refuse(connection, refusal.status, refusal.message)
        with self._lock:
            if self._clients >= MAX_CLIENTS:
                return self._refuse(connection, 503, f"at most {MAX_CLIENTS} clients")
        return None

    # ---- one client ------------------------------------------------------------------------------
    def _connection(self, conn) -> None:
        from websockets.exceptions import ConnectionClosed

        with self._lock:
            self._clients += 1
        proto = BridgeProtocol(self.services, self.feed)
        send_lock = threading.Lock()
        calls = ThreadPoolExecutor(max_workers=MAX_CALLS, thread_name_prefix="rapid-bridge-call")
        pending = threading.BoundedSemaphore(MAX_CALLS * 4)
        closed = threading.Event()

        def send(frames: list[dict]) -> None:
            for f in frames:
                text = json.dumps(f, default=str)
                with send_lock:
                    conn.send(text)

        def answer(raw) -> None:
            try:
                if not closed.is_set():
                    send(proto.handle(raw))
            except ConnectionClosed:
                closed.set()
            finally:
                pending.release()

        try:
            while not closed.is_set():
                try:
                    raw = conn.recv(timeout=TICK_S)
                except TimeoutError:
                    raw = None
                if raw is not None:
                    self.frames_in += 1
                    if _is_service_call(raw):
                        if pending.acquire(blocking=False):
                            calls.submit(answer, raw)
                        else:
                            send(
                                [
                                    {
                                        "op": "status",
                                        "level": "error",
                                        "msg": "too many service calls in flight",
                                    }
                                ]
                            )
                    else:
                        send(proto.handle(raw))
                send(proto.due(time.monotonic()))
        except ConnectionClosed:
            pass
        finally:
            closed.set()
            calls.shutdown(wait=False, cancel_futures=True)
            with self._lock:
                self._clients -= 1


_CALL = re.compile(r'"op"\s*:\s*"call_service"')


def _is_service_call(raw: str | bytes) -> bool:
    """Whether the frame looks like a service call (run beside the receive loop); the protocol
    decides what it really is."""
    head = raw[:300] if isinstance(raw, str) else raw[:300].decode("utf-8", "replace")
    return _CALL.search(head) is not None
