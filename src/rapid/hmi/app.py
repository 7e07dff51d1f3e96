"""The console's Starlette app: routes onto `ConsoleServer`, every error a JSON body.

The main views answer from the console's cache in the event loop (no thread, no store query);
the actions run in Starlette's thread pool (they write the store through the skills). An unknown
route is a JSON 404, a method the route does not take a JSON 405 with `Allow`, a fault a JSON 500;
`JsonH11Protocol` answers what the HTTP parser itself refuses (a bad Content-Length, a body cut
short) as a JSON 400 instead of uvicorn's plain text.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Route
from uvicorn.protocols.http.h11_impl import H11Protocol

from rapid import bounds
from rapid.errors import RapidError

if TYPE_CHECKING:
    from rapid.hmi.server import ConsoleServer

__all__ = ["build_app", "JsonH11Protocol", "console_protocol"]

_NO_STORE = {"Cache-Control": "no-store"}


class JsonH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with its own refusals (a request it cannot parse) as JSON."""

    def send_400_response(self, msg: str) -> None:
        import h11

        body = json.dumps({"error": f"bad HTTP request: {msg}"}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"connection", b"close"),
        ]
        try:
            self.transport.write(self.conn.send(h11.Response(status_code=400, headers=headers)))
            self.transport.write(self.conn.send(h11.Data(data=body)))
            self.transport.write(self.conn.send(h11.EndOfMessage()))
        except h11.LocalProtocolError:  # a response was under way already
            pass
        self.transport.close()


def console_protocol(console: ConsoleServer, guard: Any) -> type[JsonH11Protocol]:
    """The console's HTTP protocol: a plain `GET` of a main view on an idle keep-alive
    connection is answered straight from the cache with one write, once `guard` (the same
    `rapid.guard.Guard` the app's middleware applies) lets it pass; anything else (another
    method or path, a query, a body, `Connection: close`, a refusal, a request split over
    reads or pipelined) goes through h11 and the app as usual. With 200 pages polling, the
    HTTP parser is most of the console's work: this path skips it for what they ask most."""
    import h11

    class ConsoleProtocol(JsonH11Protocol):
        def data_received(self, data: bytes) -> None:
            if not self._answered_from_cache(data):
                super().data_received(data)

        def _answered_from_cache(self, data: bytes) -> bool:
            if not data.startswith(b"GET /api/") or not data.endswith(b"\r\n\r\n"):
                return False
            if data.count(b"\r\n\r\n") != 1 or len(data) > 8192:
                return False
            if self.cycle is not None and not self.cycle.response_complete:
                return False
            conn = self.conn
            if conn.our_state is not h11.IDLE or conn.their_state is not h11.IDLE:
                return False
            if conn.trailing_data[0]:
                return False  # h11 holds part of a request: it must see the rest
            lines = data[:-4].decode("latin-1").split("\r\n")
            request = lines[0].split(" ")
            if len(request) != 3 or request[2] != "HTTP/1.1":
                return False
            path, _, query = request[1].partition("?")
            name = _CACHED_QUERIES.get((path, query.encode())) if query else _CACHED.get(path)
            if name is None:
                return False
            headers = []
            for line in lines[1:]:
                key, sep, value = line.partition(":")
                if not sep or not key or key != key.strip():
                    return False
                headers.append((key, value.strip()))
                low = key.lower()
                if low in ("content-length", "transfer-encoding", "upgrade", "expect"):
                    return False
                if low == "connection" and value.strip().lower() != "keep-alive":
                    return False
            if guard.check(headers, path=path, query=query) is not None:
                return False  # the app's middleware answers the refusal
            body = console.state.bytes_of(name)
            self._unset_keepalive_if_required()
            self.transport.write(
                b"HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncache-control: no-store"
                b"\r\ncontent-length: %d\r\n\r\n%s" % (len(body), body)
            )
            self.server_state.total_requests += 1
            self.timeout_keep_alive_task = self.loop.call_later(
                self.timeout_keep_alive, self.timeout_keep_alive_handler
            )
            return True

    return ConsoleProtocol


def _json(data: Any, status: int = 200) -> Response:
    return Response(
        json.dumps(data, default=str).encode(),
        status_code=status,
        media_type="application/json",
        headers=_NO_STORE,
    )


def _cached(raw: bytes) -> Response:
    return Response(raw, media_type="application/json", headers=_NO_STORE)


def _error(status: int, message: str, headers: dict[str, str] | None = None) -> Response:
    return JSONResponse(
        {"error": message}, status_code=status, headers={**_NO_STORE, **(headers or {})}
    )


def build_app(console: ConsoleServer) -> Starlette:
    """The app serving `console` (routes in `rapid.hmi.server`'s docstring)."""
    from rapid.hmi.server import _STATIC, STATIC_DIR, _HttpError, event_stream

    async def body_of(request: Request) -> dict[str, Any]:
        raw = await request.body()  # checked by the guard before this point
        try:
            data = bounds.parse_json(raw or b"null", max_bytes=len(raw) + 1, max_depth=64)
        except RapidError as exc:
            raise _HttpError(400, str(exc)) from None
        if not isinstance(data, dict):
            raise _HttpError(400, "the body must be a JSON object")
        return data

    def query(request: Request) -> dict[str, str]:
        out: dict[str, str] = {}
        for key in request.query_params:
            values = request.query_params.getlist(key)
            if len(values) > 1:
                raise _HttpError(400, f"{key} given {len(values)} times")
            out[key] = values[0]
        return out

    # ---- pages --------------------------------------------------------------------------------
    async def index(request: Request) -> Response:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html; charset=utf-8",
                            headers=_NO_STORE)  # fmt: skip

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in _STATIC:
            raise _HttpError(404, f"no static file {name!r}")
        return FileResponse(STATIC_DIR / name, media_type=_STATIC[name], headers=_NO_STORE)

    # ---- views (from the cache) ---------------------------------------------------------------
    def view(name: str):
        async def handler(request: Request) -> Response:
            return _cached(console.state.bytes_of(name))

        return handler

    async def parts(request: Request) -> Response:
        q = query(request)
        return _json(console.parts(q.get("step"), q.get("state")))

    async def part(request: Request) -> Response:
        return _json(console.part(request.path_params["part_id"]))

    async def events(request: Request) -> Response:
        return _json(console.events(query(request)))

    async def attempt_trace(request: Request) -> Response:
        return _json(console.attempt_trace(request.path_params["n"]))

    async def frame(request: Request) -> Response:
        return Response(console.frame_jpeg(), media_type="image/jpeg", headers=_NO_STORE)

    async def report_file(request: Request) -> Response:
        path = console.report_file(request.path_params["name"])
        kind = {"png": "image/png", "json": "application/json", "md": "text/markdown"}
        return FileResponse(path, media_type=kind[path.suffix[1:]], headers=_NO_STORE)

    async def stream(request: Request) -> Response:
        q = query(request)
        since = q.get("since")
        start = None
        if since is not None:
            if not since.isdigit():
                raise _HttpError(400, f"since must be an integer >= 0, got {since[:40]!r}")
            start = int(since)
        return StreamingResponse(
            event_stream(console, start),
            media_type="text/event-stream",
            headers={**_NO_STORE, "X-Accel-Buffering": "no"},
        )

    # ---- actions (in the thread pool) ---------------------------------------------------------
    def action(fn, *params: str):
        async def handler(request: Request) -> Response:
            body = await body_of(request)
            args = [request.path_params[p] for p in params]

            def act() -> Any:
                out = fn(*args, body)
                console.state.refresh()  # the page sees what it did at once
                return out

            return _json(await run_in_threadpool(act))

        return handler

    routes = [
        Route("/", index, methods=["GET"]),
        Route("/index.html", index, methods=["GET"]),
        Route("/static/{name}", static, methods=["GET"]),
        Route("/api/status", view("status"), methods=["GET"]),
        Route("/api/parts", parts, methods=["GET"]),
        Route("/api/parts/{part_id}", part, methods=["GET"]),
        Route("/api/events", events, methods=["GET"]),
        Route("/api/requests", view("requests"), methods=["GET"]),
        Route("/api/requests/{request_id}", action(console.answer, "request_id"), methods=["POST"]),
        Route("/api/steps/{step_id}/confirm", action(console.confirm, "step_id"), methods=["POST"]),
        Route("/api/control", action(console.act), methods=["POST"]),
        Route("/api/detections", view("detections"), methods=["GET"]),
        Route("/api/camera", view("camera"), methods=["GET"]),
        Route("/api/camera/frame.jpg", frame, methods=["GET"]),
        Route("/api/current", view("current"), methods=["GET"]),
        Route("/api/attempts/{n:int}/trace", attempt_trace, methods=["GET"]),
        Route("/api/review", view("review"), methods=["GET"]),
        Route("/api/review/reject", action(console.reject_detection), methods=["POST"]),
        Route("/api/review/add", action(console.add_fastener), methods=["POST"]),
        Route(
            "/api/review/{step_id}/approve", action(console.approve, "step_id"), methods=["POST"]
        ),
        Route(
            "/api/review/{step_id}/decline", action(console.decline, "step_id"), methods=["POST"]
        ),
        Route("/api/runs", view("runs"), methods=["GET"]),
        Route("/api/report/{name}", report_file, methods=["GET"]),
        Route("/api/chat", view("chat"), methods=["GET"]),
        Route("/api/chat", action(console.send_chat), methods=["POST"]),
        Route("/api/stream", stream, methods=["GET"]),
    ]

    async def http_error(request: Request, exc: Exception) -> Response:
        if isinstance(exc, _HttpError):
            return _error(exc.status, str(exc))
        assert isinstance(exc, HTTPException)
        if exc.status_code == 404:
            return _error(404, f"no route {request.method} {request.url.path}")
        if exc.status_code == 405:
            allow = (exc.headers or {}).get("Allow", "")
            return _error(
                405,
                f"{request.method} is not allowed on {request.url.path} (allowed: {allow})",
                {"Allow": allow},
            )
        return _error(exc.status_code, str(exc.detail))

    async def rapid_error(request: Request, exc: Exception) -> Response:
        return _error(400, str(exc))

    async def fault(request: Request, exc: Exception) -> Response:
        return _error(500, f"internal error ({type(exc).__name__}: {exc})"[:500])

    app = Starlette(
        routes=routes,
        exception_handlers={
            HTTPException: http_error,
            _HttpError: http_error,
            RapidError: rapid_error,
            Exception: fault,
        },
    )
    return CachedViews(app, console)


_CACHED = {f"/api/{name}": name for name in
           ("status", "requests", "detections", "camera", "current", "review", "runs", "chat")}  # fmt: skip
_CACHED["/api/parts"] = "parts"
_CACHED["/api/events"] = "events"  # the latest DEFAULT_EVENTS
_CACHED_QUERIES = {("/api/events", b"limit=100"): "events"}
_HEADERS = [
    (b"content-type", b"application/json"),
    (b"cache-control", b"no-store"),
]


class CachedViews:
    """The fast path: a `GET` of a main view without a query is answered with the cached bytes
    at once (no routing, no thread); everything else goes to `app`. A page's stream and its
    polls cost the same whatever the number of pages."""

    def __init__(self, app: Any, console: ConsoleServer) -> None:
        self.app = app
        self.console = console

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "http" and scope["method"] in ("GET", "HEAD"):
            query = scope.get("query_string") or b""
            name = _CACHED_QUERIES.get((scope["path"], query)) or (
                None if query else _CACHED.get(scope["path"])
            )
            if name is not None:
                body = self.console.state.bytes_of(name)
                headers = [*_HEADERS, (b"content-length", str(len(body)).encode())]
                await send({"type": "http.response.start", "status": 200, "headers": headers})
                await send({"type": "http.response.body",
                            "body": b"" if scope["method"] == "HEAD" else body})  # fmt: skip
                return
        await self.app(scope, receive, send)
