"""Streamable HTTP transport of the MCP server, safe by default (DESIGN.md principle 6).

Following the MCP transport spec's security notes: the server binds to 127.0.0.1 unless told
otherwise; every request's `Origin` header, when present, must be an allowed origin (a browser
page elsewhere cannot drive the robot: DNS rebinding); and when the server is bound beyond the
loopback interface an operator token is required (`Authorization: Bearer <token>` on every
request; starting without one is refused). A token may also be set on localhost. Every POST body
is checked before the SDK parses it (`rapid.bounds`: size 413; bad UTF-8, deep nesting, a runaway
number 400), and a fault is a JSON 500, never a traceback. The rule is the cell's one network
guard (`rapid.guard`, shared with the console and the bridge); refusals come back in JSON-RPC's
error shape, and bound on loopback a request naming another `Host` is refused (403).

    with HttpMcpServer(build_server(tools, "generic"), port=0) as srv:
        url = srv.url          # http://127.0.0.1:<port>/mcp
"""

from __future__ import annotations

import threading
from typing import Any

from rapid import guard
from rapid.errors import RapidError
from rapid.guard import LOOPBACK_ORIGINS, Guard, GuardMiddleware, is_loopback, operator_token

__all__ = [
    "MAX_BODY_BYTES",
    "MAX_JSON_DEPTH",
    "GuardMiddleware",
    "HttpMcpServer",
    "is_loopback",
    "operator_token",
    "serve_http",
    "guarded_app",
]

MCP_PATH = "/mcp"
MAX_BODY_BYTES = 1024 * 1024
"""A JSON-RPC request body [bytes]; more is answered 413 before it is parsed."""
MAX_JSON_DEPTH = 32
"""Nesting of a JSON-RPC request body; deeper is answered 400 before it is parsed (a tool's
arguments need a few levels)."""

_JSONRPC_CODES = {400: -32700, 413: -32600, 500: -32603}


def jsonrpc_error(status: int, message: str) -> dict[str, Any]:
    """A refusal in JSON-RPC's shape (the MCP client reads `error.message`)."""
    code = _JSONRPC_CODES.get(status, -32001)
    return {"jsonrpc": "2.0", "id": None, "error": {"code": code, "message": message}}


def _check_bind(host: str, token: str | None) -> None:
    guard.check_bind(host, token, what="the MCP server (a robot that moves)")


def guarded_app(
    server: Any, *, host: str, token: str | None, allowed_origins: list[str] | None = None
):
    """The server's streamable HTTP ASGI app behind `GuardMiddleware`."""
    _check_bind(host, token)
    origins = list(allowed_origins or []) + list(LOOPBACK_ORIGINS)
    return GuardMiddleware(
        server.streamable_http_app(),
        Guard(host, token=token, allowed_origins=origins),
        error_body=jsonrpc_error,
        max_body_bytes=MAX_BODY_BYTES,
        max_depth=MAX_JSON_DEPTH,
    )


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
