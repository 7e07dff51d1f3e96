"""The network guard shared by the console, the MCP HTTP server and the bridge (DESIGN.md, 6).

One rule for every service the cell exposes:

- it binds 127.0.0.1 unless told otherwise, and bound beyond the loopback interface it refuses to
  start without an operator token (`check_bind`, at least `MIN_TOKEN_CHARS` characters);
- bound on loopback, a request whose `Host` names another machine is refused (403): a page
  elsewhere cannot reach the service through DNS rebinding;
- a request whose `Origin`, when present, is not an allowed origin is refused (403): the
  service's own origin (`same_origin`), the listed ones (`http://host:port`, `:*` for any port);
- with a token, a request without `Authorization: Bearer <token>` (or `?token=` where the service
  allows it: a browser's `EventSource` and WebSocket cannot set headers) is refused (401);
- a repeated `Host`, `Origin` or `Authorization` header is refused (400);
- a request body is checked before any parser sees it: at most `max_body_bytes` (413), then UTF-8,
  nested at most `max_depth` deep, no runaway number literal (400: `rapid.bounds`).

`Guard.check(...)` decides on the headers (the bridge's WebSocket handshake calls it);
`GuardMiddleware` applies it and the body limits to an ASGI app (the console, the MCP server) and
answers every refusal, and any fault of the app, as JSON in the service's own shape.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import os
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from rapid import bounds
from rapid.errors import ValidationError

__all__ = [
    "BODY_METHODS",
    "MIN_TOKEN_CHARS",
    "Guard",
    "GuardMiddleware",
    "Refusal",
    "check_bind",
    "is_loopback",
    "operator_token",
    "plain_error",
]

MIN_TOKEN_CHARS = 16
BODY_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
LOOPBACK_ORIGINS = ("http://127.0.0.1:*", "http://localhost:*", "http://[::1]:*")
"""Browser origins on this machine, any port (the MCP server's and the bridge's default)."""
_SINGLE_HEADERS = ("host", "origin", "authorization")


def is_loopback(host: str) -> bool:
    """Whether `host` (a name or an address, IPv6 with or without brackets) is this machine's
    loopback interface."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def operator_token(token_file: str | None) -> str | None:
    """The operator token: the first line of `token_file`, else `RAPID_OPERATOR_TOKEN`, else None."""
    if token_file:
        path = Path(token_file)
        if not path.is_file():
            raise ValidationError(f"token file {path} does not exist", path="token_file")
        return path.read_text().strip() or None
    return os.environ.get("RAPID_OPERATOR_TOKEN") or None


def check_bind(host: str, token: str | None, *, what: str = "the service") -> None:
    """Refuse (`ValidationError`, nothing started) to serve `what` beyond loopback without a
    token, or with a token shorter than `MIN_TOKEN_CHARS`."""
    if not is_loopback(host) and not token:
        raise ValidationError(
            f"serving {what} on {host!r} exposes the cell: give an operator token (--token-file "
            "or RAPID_OPERATOR_TOKEN), or bind to 127.0.0.1",
            path="host",
        )
    if token is not None and len(token) < MIN_TOKEN_CHARS:
        raise ValidationError(
            f"the operator token must be at least {MIN_TOKEN_CHARS} characters", path="token"
        )


@dataclass(frozen=True)
class Refusal:
    """Why a request is refused: the HTTP status and a message for the client."""

    status: int
    message: str


def _host_name(host_header: str) -> str:
    """The name of a `Host` header (`[::1]:8765` -> `::1`, `localhost:80` -> `localhost`)."""
    h = host_header.strip()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


@dataclass
class Guard:
    """The guard of a service bound on `host` (see the module docstring).

    token: the operator token (None: none asked; `check_bind` decides whether that may be);
    allowed_origins: origins allowed besides the service's own (`:*`: any port);
    same_origin: allow `Origin` equal to `http://<the request's Host>` (a page the service serves);
    query_token: accept the token as `?token=` too;
    token_exempt: paths that need no token (a static page that holds no data).
    """

    host: str = "127.0.0.1"
    token: str | None = None
    allowed_origins: Iterable[str] = ()
    same_origin: bool = False
    query_token: bool = False
    token_exempt: Callable[[str], bool] = field(default=lambda path: False)

    def __post_init__(self) -> None:
        self.allowed_origins = tuple(o.rstrip("/") for o in self.allowed_origins)
        self.loopback = is_loopback(self.host)

    def origin_allowed(self, origin: str, host_header: str | None = None) -> bool:
        origin = origin.rstrip("/")
        if self.same_origin and host_header and origin == f"http://{host_header.strip()}":
            return True
        for allowed in self.allowed_origins:
            if origin == allowed:
                return True
            wildcard = allowed.endswith(":*") and origin.startswith(allowed[:-1])
            if wildcard and origin[len(allowed) - 1 :].isdigit():
                return True
        return False

    def check(
        self,
        headers: Iterable[tuple[str, str]],
        *,
        path: str = "/",
        query: str = "",
    ) -> Refusal | None:
        """The refusal of a request with `headers` (name, value pairs, any case) for `path`,
        or None when it may pass."""
        seen: dict[str, list[str]] = {}
        for name, value in headers:
            seen.setdefault(name.lower(), []).append(value)
        for name in _SINGLE_HEADERS:
            if len(seen.get(name, ())) > 1:
                return Refusal(400, f"more than one {name.title()} header")
        host = (seen.get("host") or [None])[0]
        if self.loopback and host is not None and not is_loopback(_host_name(host)):
            return Refusal(403, f"host {host[:100]!r} is not this server's")
        origin = (seen.get("origin") or [None])[0]
        if origin is not None and not self.origin_allowed(origin, host):
            return Refusal(403, f"origin {origin[:100]!r} is not allowed")
        if self.token is not None and not self.token_exempt(path):
            auth = (seen.get("authorization") or [""])[0]
            given = auth[7:] if auth.lower().startswith("bearer ") else ""
            if not given and self.query_token:
                given = (parse_qs(query).get("token") or [""])[0]
            if not given or not hmac.compare_digest(given.encode(), self.token.encode()):
                how = "Authorization: Bearer" + (" or ?token=" if self.query_token else "")
                return Refusal(401, f"an operator token is required ({how})")
        return None


def plain_error(status: int, message: str) -> dict[str, Any]:
    """The console's error body: `{"error": message}`."""
    return {"error": message}


ErrorBody = Callable[[int, str], Mapping[str, Any]]


class GuardMiddleware:
    """ASGI middleware: `guard`'s refusals, the body limits, and a JSON 500 (no traceback) for a
    fault of `app`, each answered with `error_body(status, message)` as JSON. Lifespan and other
    scopes pass through.

    require_json: a body must be `Content-Type: application/json` (415 otherwise: a page on
    another origin cannot post a plain form); max_body_bytes, max_depth: the body limits.
    """

    def __init__(
        self,
        app: Any,
        guard: Guard,
        *,
        error_body: ErrorBody = plain_error,
        max_body_bytes: int = bounds.MAX_BODY_BYTES,
        max_depth: int = bounds.MAX_JSON_DEPTH,
        require_json: bool = False,
    ) -> None:
        self.app = app
        self.guard = guard
        self.error_body = error_body
        self.max_body_bytes = max_body_bytes
        self.max_depth = max_depth
        self.require_json = require_json

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        raw = [(k.decode("latin-1"), v.decode("latin-1")) for k, v in scope["headers"]]
        refusal = self.guard.check(
            raw, path=scope.get("path", "/"), query=scope.get("query_string", b"").decode("latin-1")
        )
        if refusal is not None:
            await self.reply(send, refusal.status, refusal.message)
            return
        if scope.get("method") in BODY_METHODS:
            headers = {k.lower(): v for k, v in raw}
            refusal, receive = await self._bounded_body(headers, receive)
            if refusal is not None:
                await self.reply(send, refusal.status, refusal.message)
                return
        await self._guarded(scope, receive, send)

    async def _guarded(self, scope: dict, receive: Any, send: Any) -> None:
        started = False

        async def tracked_send(message: dict) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracked_send)
        except Exception as exc:
            logging.getLogger(__name__).error("request failed: %s: %s", type(exc).__name__, exc)
            if not started:
                await self.reply(send, 500, f"internal error ({type(exc).__name__})")

    async def _bounded_body(
        self, headers: dict[str, str], receive: Any
    ) -> tuple[Refusal | None, Any]:
        """Read the body whole (at most `max_body_bytes`) and check it before any parser does.
        Returns (None, a `receive` that replays it) or (the refusal, None)."""
        limit = self.max_body_bytes
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                return Refusal(400, f"bad Content-Length {length[:40]!r}"), None
            if int(length) > limit:
                return Refusal(413, f"the body is limited to {limit} bytes"), None
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return Refusal(400, "the client went away before the body ended"), None
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                return Refusal(413, f"the body is limited to {limit} bytes"), None
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if body and self.require_json:
            ctype = headers.get("content-type", "").split(";")[0].strip().lower()
            if ctype != "application/json":
                return Refusal(415, "the body must be application/json"), None
        if body:
            try:
                bounds.check_json_body(body, max_bytes=limit, max_depth=self.max_depth)
            except bounds.BodyTooLarge as exc:
                return Refusal(413, str(exc)), None
            except bounds.MalformedBody as exc:
                return Refusal(400, str(exc)), None
        sent = False

        async def replay() -> dict:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # after the body: the disconnect, when it comes

        return None, replay

    async def reply(self, send: Callable[[dict], Awaitable[None]], status: int, message: str):
        body = json.dumps(self.error_body(status, message)).encode()
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"cache-control", b"no-store"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})
