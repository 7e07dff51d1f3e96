"""Streamable HTTP transport of the MCP server, safe by default (DESIGN.md principle 6).

Following the MCP transport spec's security notes: the server binds to 127.0.0.1 unless told
otherwise; every request's `Origin` header, when present, must be an allowed origin (a browser
page elsewhere cannot drive the robot: DNS rebinding); and when the server is bound beyond the
loopback interface an operator token is required (`Authorization: Bearer <token>` on every
request; starting without one is refused). A token may also be set on localhost.

    with HttpMcpServer(build_server(tools, "generic"), port=0) as srv:
        url = srv.url          # http://127.0.0.1:<port>/mcp
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import threading
from typing import Any

from rapid.errors import RapidError, ValidationError

__all__ = [
    "GuardMiddleware",
    "HttpMcpServer",
    "is_loopback",
    "operator_token",
    "serve_http",
    "guarded_app",
]

MCP_PATH = "/mcp"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def operator_token(token_file: str | None) -> str | None:
    """The operator token: the first line of `token_file`, else `RAPID_OPERATOR_TOKEN`, else None."""
    import os
    from pathlib import Path

    if token_file:
        path = Path(token_file)
        if not path.is_file():
            raise ValidationError(f"token file {path} does not exist", path="token_file")
        return path.read_text().strip() or None
    return os.environ.get("RAPID_OPERATOR_TOKEN") or None


class GuardMiddleware:
    """ASGI middleware: refuse a cross-origin request (403) and, when `token` is set, one
    without `Authorization: Bearer <token>` (401). Lifespan and other scopes pass through."""

    def __init__(self, app: Any, *, allowed_origins: list[str], token: str | None = None) -> None:
        self.app = app
        self.allowed_origins = [o.rstrip("/") for o in allowed_origins]
        self.token = token

    def origin_allowed(self, origin: str) -> bool:
        origin = origin.rstrip("/")
        for allowed in self.allowed_origins:
            if origin == allowed:
                return True
            if allowed.endswith(":*") and origin.startswith(allowed[:-1]):
                port = origin[len(allowed) - 1 :]
                if port.isdigit():
                    return True
        return False

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        origin = headers.get("origin")
        if origin is not None and not self.origin_allowed(origin):
            await _reply(send, 403, f"origin {origin!r} is not allowed")
            return
        if self.token is not None:
            auth = headers.get("authorization", "")
            given = auth[7:] if auth.lower().startswith("bearer ") else ""
            if not given or not hmac.compare_digest(given.encode(), self.token.encode()):
                await _reply(send, 401, "an operator token is required (Authorization: Bearer)")
                return
        await self.app(scope, receive, send)


async def _reply(send: Any, status: int, message: str) -> None:
    body = json.dumps(
        {"jsonrpc": "2.0", "id": None, "error": {"code": -32001, "message": message}}
    ).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _check_bind(host: str, token: str | None) -> None:
    if not is_loopback(host) and not token:
        raise ValidationError(
            f"binding the MCP server to {host!r} exposes a robot that moves: give an operator "
            "token (--token-file or RAPID_OPERATOR_TOKEN), or bind to 127.0.0.1",
            path="host",
        )
    if token is not None and len(token) < 16:
        raise ValidationError("the operator token must be at least 16 characters", path="token")


def guarded_app(
    server: Any, *, host: str, token: str | None, allowed_origins: list[str] | None = None
):
    """The server's streamable HTTP ASGI app behind `GuardMiddleware`."""
    _check_bind(host, token)
    origins = list(allowed_origins or []) + [
        "http://127.0.0.1:*",
        "http://localhost:*",
        "http://[::1]:*",
    ]
    return GuardMiddleware(server.streamable_http_app(), allowed_origins=origins, token=token)


class HttpMcpServer:
    """The MCP server on streamable HTTP in a background thread (uvicorn).

    Args:
        server: a FastMCP server (`build_server`).
        host, port: where to bind (port 0: an ephemeral port, see `port` after start).
        token: the operator token (required when `host` is not loopback).
        allowed_origins: extra allowed `Origin` values (`http://host:port`, `:*` for any port).
    """

    def __init__(
        self,
        server: Any,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None = None,
        allowed_origins: list[str] | None = None,
    ) -> None:
        import logging

        import uvicorn

        # A client closing its session races the server's SSE writer; the SDK logs that benign
        # race as an error with a traceback.
        logging.getLogger("mcp.server.streamable_http").setLevel(logging.CRITICAL)
        app = guarded_app(server, host=host, token=token, allowed_origins=allowed_origins)
        self.host = host
        self._uv = uvicorn.Server(
            uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="on")
        )
        self._thread = threading.Thread(target=self._uv.run, name="rapid-mcp-http", daemon=True)
        self.port = port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}{MCP_PATH}"

    def start(self, timeout_s: float = 20.0) -> HttpMcpServer:
        self._thread.start()
        import time

        t0 = time.monotonic()
        while not self._uv.started:
            if not self._thread.is_alive() or time.monotonic() - t0 > timeout_s:
                raise RapidError(f"the MCP HTTP server did not start on {self.host}:{self.port}")
            time.sleep(0.02)
        sock = self._uv.servers[0].sockets[0]
        self.port = int(sock.getsockname()[1])
        return self

    def stop(self) -> None:
        self._uv.should_exit = True
        self._thread.join(timeout=10)

    def __enter__(self) -> HttpMcpServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_http(
    server: Any,
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    token: str | None = None,
    allowed_origins: list[str] | None = None,
) -> None:
    """Serve in the foreground until interrupted."""
    import uvicorn

    app = guarded_app(server, host=host, token=token, allowed_origins=allowed_origins)
    uvicorn.run(app, host=host, port=port, log_level="warning")
