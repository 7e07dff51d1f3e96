"""The network guard every service shares (`rapid.guard`): hostile header tables, the bind rule,
and the ASGI middleware's body limits answered as JSON before the app (or any parser) runs."""

from __future__ import annotations

import asyncio
import json

import pytest

from rapid.errors import ValidationError
from rapid.guard import Guard, GuardMiddleware, check_bind, is_loopback

TOKEN = "operator-token-0123456789"


@pytest.mark.parametrize(
    ("host", "loopback"),
    [("127.0.0.1", True), ("localhost", True), ("::1", True), ("[::1]", True),
     ("127.8.0.1", True), ("0.0.0.0", False), ("192.168.1.20", False), ("evil.example", False),
     ("", False)],
)  # fmt: skip
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_binding_beyond_loopback_needs_a_long_token():
    for host in ("0.0.0.0", "192.168.1.20", "::"):
        with pytest.raises(ValidationError, match="operator token"):
            check_bind(host, None)
    with pytest.raises(ValidationError, match="16 characters"):
        check_bind("0.0.0.0", "short")
    check_bind("127.0.0.1", None)
    check_bind("0.0.0.0", TOKEN)


LOCAL = [("Host", "127.0.0.1:8765")]


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        (LOCAL, None),
        ([("Host", "localhost:8765")], None),
        ([("Host", "[::1]:8765")], None),
        ([("host", "evil.example:8765")], 403),  # DNS rebinding
        ([("Host", "127.0.0.1.evil.example")], 403),
        (LOCAL + [("Origin", "http://127.0.0.1:8765")], None),  # the page it serves
        (LOCAL + [("Origin", "http://evil.example")], 403),
        (LOCAL + [("Origin", "http://127.0.0.1:9999")], 403),  # another local page
        (LOCAL + [("Origin", "null")], 403),
        (LOCAL + [("Host", "127.0.0.1:8765")], 400),  # two Host headers
        (LOCAL + [("Origin", "http://127.0.0.1:8765"), ("origin", "http://x")], 400),
    ],
)
def test_host_and_origin(headers, status):
    g = Guard("127.0.0.1", same_origin=True)
    refusal = g.check(headers)
    assert (refusal and refusal.status) == status


def test_listed_origins_with_a_port_wildcard():
    g = Guard("127.0.0.1", allowed_origins=["http://127.0.0.1:*", "https://app.foxglove.dev/"])
    assert g.check(LOCAL + [("Origin", "http://127.0.0.1:5173")]) is None
    assert g.check(LOCAL + [("Origin", "https://app.foxglove.dev")]) is None
    assert g.check(LOCAL + [("Origin", "http://127.0.0.1:80x")]).status == 403
    assert g.check(LOCAL + [("Origin", "http://127.0.0.1.evil:80")]).status == 403


@pytest.mark.parametrize(
    ("headers", "query", "status"),
    [
        ([], "", 401),
        ([("Authorization", "Bearer wrong-token-wrong-token")], "", 401),
        ([("Authorization", f"Basic {TOKEN}")], "", 401),
        ([("Authorization", f"Bearer {TOKEN}")], "", None),
        ([("authorization", f"bearer {TOKEN}")], "", None),
        ([], f"token={TOKEN}", None),  # an EventSource cannot set headers
        ([], "token=nope", 401),
        ([("Authorization", f"Bearer {TOKEN}"), ("Authorization", "Bearer x")], "", 400),
    ],
)
def test_the_token(headers, query, status):
    g = Guard("0.0.0.0", token=TOKEN, query_token=True, token_exempt=lambda p: p == "/")
    refusal = g.check(headers, path="/api/status", query=query)
    assert (refusal and refusal.status) == status
    assert g.check([], path="/") is None  # the page holds no data
    assert Guard("0.0.0.0", token=TOKEN).check([], query=f"token={TOKEN}").status == 401


def _call(mw, method="POST", headers=(("host", "127.0.0.1:1"),), chunks=(b"",)):
    """Run the middleware on one request; returns (status, JSON body, whether the app ran)."""
    ran = {"app": False}
    sent: list[dict] = []

    async def app(scope, receive, send):
        ran["app"] = True
        body = b""
        while True:
            m = await receive()
            body += m.get("body", b"")
            if not m.get("more_body"):
                break
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": body})

    mw.app = app
    queue = [{"type": "http.request", "body": c, "more_body": i < len(chunks) - 1}
             for i, c in enumerate(chunks)]  # fmt: skip

    async def receive():
        return queue.pop(0) if queue else {"type": "http.disconnect"}

    async def send(m):
        sent.append(m)

    scope = {"type": "http", "method": method, "path": "/api/x", "query_string": b"",
             "headers": [(k.encode(), v.encode()) for k, v in headers]}  # fmt: skip
    asyncio.run(mw(scope, receive, send))
    body = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return sent[0]["status"], body, ran["app"]


JSON = (("host", "127.0.0.1:1"), ("content-type", "application/json"))


@pytest.mark.parametrize(
    ("headers", "chunks", "status", "word"),
    [
        (JSON, (b'{"a": 1}',), 200, None),
        (JSON, (b'{"a": ', b"1}"), 200, None),  # a body in two chunks, replayed whole
        (JSON, (b"x" * 2000,), 413, "limited"),
        (JSON + (("content-length", "99999"),), (b"{}",), 413, "limited"),
        (JSON + (("content-length", "-1"),), (b"{}",), 400, "Content-Length"),
        (JSON, (b"[" * 100,), 400, "deeper"),
        (JSON, (b'{"a": "\xff"}',), 400, "UTF-8"),
        (JSON, (b'{"a": ' + b"1" * 200 + b"}",), 400, "number"),
        ((("host", "127.0.0.1:1"), ("content-type", "text/plain")), (b"{}",), 415, "json"),
        ((("host", "127.0.0.1:1"),), (b"{}",), 415, "json"),
        (JSON + (("origin", "http://evil.example"),), (b"{}",), 403, "origin"),
    ],
)
def test_the_middleware_refuses_before_the_app(headers, chunks, status, word):
    mw = GuardMiddleware(None, Guard("127.0.0.1"), max_body_bytes=1000, max_depth=8,
                         require_json=True)  # fmt: skip
    got, body, ran = _call(mw, headers=headers, chunks=chunks)
    assert got == status
    if word is not None:
        assert not ran and word in json.loads(body)["error"]
    else:
        assert ran and body == b"".join(chunks)


def test_a_fault_of_the_app_is_a_json_500():
    async def broken(scope, receive, send):
        raise RuntimeError("boom: a secret path /home/x")

    mw = GuardMiddleware(broken, Guard("127.0.0.1"))
    sent = []

    async def send(m):
        sent.append(m)

    async def receive():
        return {"type": "http.request", "body": b""}

    scope = {"type": "http", "method": "GET", "path": "/", "query_string": b"", "headers": []}
    asyncio.run(mw(scope, receive, send))
    assert sent[0]["status"] == 500
    body = json.loads(sent[1]["body"])
    assert body == {"error": "internal error (RuntimeError)"}  # no message, no traceback
