"""The console's JSON API on a real socket over a real SQLite store: what it shows, what it does
through the operator channel and the run control, and bad requests that change nothing."""

from __future__ import annotations

import json
import socket
import threading
import time
import urllib.error
import urllib.request

import pytest

from rapid.cell.spec import CellSpec
from rapid.errors import StoreError
from rapid.hmi import ConsoleServer, WebOperator
from rapid.hmi.server import MAX_BODY_BYTES
from rapid.plan.templates import ioniq5
from rapid.skills.control import RunControl
from rapid.store.store import Store


@pytest.fixture
def store_path(tmp_path):
    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
    return path


@pytest.fixture
def console(store_path):
    op = WebOperator(control=RunControl())
    with ConsoleServer(store_path, operator=op, control=op.control) as server:
        yield server


def get(server, path):
    with urllib.request.urlopen(server.url.rstrip("/") + path, timeout=5) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


def get_json(server, path):
    status, _, body = get(server, path)
    return status, json.loads(body)


def call(server, method, path, body=None, ctype="application/json", raw=None):
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    req = urllib.request.Request(server.url.rstrip("/") + path, data=data, method=method)
    if ctype:
        req.add_header("Content-Type", ctype)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_status_shows_the_plan_and_the_stores_counts(console, store_path):
    status, s = get_json(console, "/api/status")
    assert status == 200
    with Store.open(store_path, readonly=True) as store:
        counts = store.counts()
        plan = store.export_plan()
    assert s["plan"]["id"] == plan.id and s["plan"]["name"] == plan.name
    assert [st["id"] for st in s["steps"]] == [st.id for st in plan.steps]
    assert {st["id"]: st["counts"] for st in s["steps"]} == counts
    assert s["totals"]["pending"] == sum(c.get("pending", 0) for c in counts.values())
    assert s["control"] == {"attached": True, "state": "running"}
    assert s["operator"] == {"attached": True, "pending": 0}


def test_the_page_and_its_assets_are_served(console):
    status, ctype, body = get(console, "/")
    assert status == 200 and ctype.startswith("text/html")
    assert b'id="steps"' in body and b"/static/app.js" in body
    for path, kind in (("/static/app.js", "javascript"), ("/static/style.css", "css")):
        status, ctype, body = get(console, path)
        assert status == 200 and kind in ctype and len(body) > 100


def test_parts_follow_the_store_and_filters_are_checked(console, store_path):
    with Store.open(store_path) as store:
        first = store.parts(step="s02")[0]
        store.override(first.id, "removed", operator="test", reason="taken off by hand")
    console.state.refresh()  # the views follow the store within WATCH_S; the test needs it now
    status, data = get_json(console, "/api/parts?step=s02&state=removed")
    assert status == 200 and [p["id"] for p in data["parts"]] == [first.id]
    assert data["parts"][0]["step"] == "s02" and data["parts"][0]["state"] == "removed"
    status, data = get_json(console, "/api/parts?step=s02")
    assert len(data["parts"]) == len([p for p in data["parts"] if p["step"] == "s02"]) > 1
    s = get_json(console, "/api/status")[1]
    assert next(st for st in s["steps"] if st["id"] == "s02")["counts"]["removed"] == 1
    for query, word in (("step=s99", "unknown step"), ("state=gone", "unknown state"),
                        ("step=s01&step=s02", "given 2 times")):  # fmt: skip
        status, data = call(console, "GET", f"/api/parts?{query}", ctype=None)
        assert status == 400 and word in data["error"]


def test_events_since_a_sequence_number(console, store_path):
    with Store.open(store_path) as store:
        a = store.append_event("skill.test.one", {"n": 1}, actor="test")
        b = store.append_event("skill.test.two", {"n": 2}, part_id="s02.screw01", actor="test")
    console.state.refresh()
    status, data = get_json(console, f"/api/events?since={a - 1}")
    assert status == 200 and [e["seq"] for e in data["events"]] == [a, b]
    assert data["events"][1]["kind"] == "skill.test.two"
    assert data["events"][1]["part_id"] == "s02.screw01" and data["last_seq"] == b
    latest = get_json(console, "/api/events?limit=1")[1]
    assert [e["seq"] for e in latest["events"]] == [b]
    for query in ("limit=0", "limit=5000", "since=-1", "since=x"):
        status, data = call(console, "GET", f"/api/events?{query}", ctype=None)
        assert status == 400 and ("limit" in data["error"] or "since" in data["error"])


def test_an_operator_request_is_answered_through_the_console(console):
    got = {}
    op = console.operator
    t = threading.Thread(target=lambda: got.setdefault("a", op.request("unplug the HV connector")))
    t.start()
    deadline = time.monotonic() + 5
    while not get_json(console, "/api/requests")[1]["pending"] and time.monotonic() < deadline:
        time.sleep(0.02)
    [req] = get_json(console, "/api/requests")[1]["pending"]
    assert req["instruction"] == "unplug the HV connector"
    assert get_json(console, "/api/status")[1]["operator"]["pending"] == 1
    # bad answers change nothing
    assert call(console, "POST", f"/api/requests/{req['id']}", {"answer": "  "})[0] == 400
    assert call(console, "POST", f"/api/requests/{req['id'] + 7}", {"answer": "done"})[0] == 404
    assert call(console, "POST", "/api/requests/abc", {"answer": "done"})[0] == 404
    assert t.is_alive()
    status, data = call(console, "POST", f"/api/requests/{req['id']}", {"answer": "done"})
    assert status == 200 and data == {"id": req["id"], "answer": "done", "operator": None}
    t.join(timeout=5)
    assert got["a"] == "done"
    after = get_json(console, "/api/requests")[1]
    assert after["pending"] == [] and after["answered"][-1]["answer"] == "done"
    # answering twice is refused
    assert call(console, "POST", f"/api/requests/{req['id']}", {"answer": "done"})[0] == 404


def test_stopping_the_run_releases_a_waiting_request(console):
    got = {}
    op = console.operator
    t = threading.Thread(target=lambda: got.setdefault("a", op.request("check the cover")))
    t.start()
    deadline = time.monotonic() + 5
    while not op.pending() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert call(console, "POST", "/api/control", {"action": "stop"}) == (
        200, {"action": "stop", "control": {"attached": True, "state": "stopped"}})  # fmt: skip
    t.join(timeout=5)
    assert got["a"] == ""  # declined
    assert call(console, "POST", "/api/control", {"action": "resume"})[0] == 409


def test_pause_and_resume_drive_the_run_control(console):
    ctl = console.control
    assert call(console, "POST", "/api/control", {"action": "pause"})[0] == 200
    assert ctl.paused and get_json(console, "/api/status")[1]["control"]["state"] == "paused"
    assert call(console, "POST", "/api/control", {"action": "resume"})[0] == 200
    assert not ctl.paused and not ctl.stopped


@pytest.mark.parametrize(
    ("kwargs", "status", "word"),
    [
        ({"body": {"action": "reboot"}}, 400, "action must be one of"),
        ({"body": None, "raw": b"{not json"}, 400, "not JSON"),
        ({"body": None, "raw": b"[1, 2]"}, 400, "JSON object"),
        ({"body": {"action": "pause"}, "ctype": "text/plain"}, 415, "application/json"),
        ({"body": None, "raw": b"x" * (MAX_BODY_BYTES + 1)}, 413, "limited"),
    ],
)
def test_bad_control_requests_change_nothing(console, kwargs, status, word):
    got, data = call(console, "POST", "/api/control", **kwargs)
    assert got == status and word in data["error"]
    assert not console.control.paused and not console.control.stopped


def test_unknown_routes(console):
    assert call(console, "GET", "/api/nothing", ctype=None)[0] == 404
    assert call(console, "POST", "/api/nothing", {"a": 1})[0] == 404


def test_a_view_only_console_refuses_to_act(store_path):
    with ConsoleServer(store_path) as server:
        s = get_json(server, "/api/status")[1]
        assert s["control"] == {"attached": False, "state": None}
        assert s["operator"] == {"attached": False, "pending": 0}
        assert call(server, "POST", "/api/control", {"action": "stop"})[0] == 409
        assert call(server, "POST", "/api/requests/1", {"answer": "done"})[0] == 409


def test_a_store_with_several_plans_needs_a_plan_id(store_path, tmp_path):
    with Store.open(store_path) as store:
        plan = ioniq5(CellSpec.default()).model_copy(update={"id": "second-pack"})
        store.import_plan(plan, actor="test")
    with pytest.raises(StoreError, match="one plan"):
        ConsoleServer(store_path)
    with pytest.raises(StoreError, match="no plan 'third'"):
        ConsoleServer(store_path, plan_id="third")
    with ConsoleServer(store_path, plan_id="second-pack") as server:
        assert get_json(server, "/api/status")[1]["plan"]["id"] == "second-pack"
    with pytest.raises(StoreError, match="no store"):
        ConsoleServer(tmp_path / "missing.sqlite")


def raw_request(server, method, path, headers, body=b""):
    """A request with exactly these headers (urllib would set Host itself)."""
    import http.client

    host, port = server.host, server.port
    conn = http.client.HTTPConnection(host, port, timeout=5)
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for k, v in headers.items():
            conn.putheader(k, v)
        conn.putheader("Content-Length", str(len(body)))
        conn.endheaders(body)
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def test_a_foreign_host_or_origin_is_refused(console):
    """DNS rebinding and cross-origin pages: refused, and nothing changes."""
    port = console.port
    ok = {"Host": f"127.0.0.1:{port}"}
    assert raw_request(console, "GET", "/api/status", ok)[0] == 200
    assert raw_request(console, "GET", "/api/status", {"Host": f"localhost:{port}"})[0] == 200
    status, body = raw_request(console, "GET", "/api/status", {"Host": f"evil.example:{port}"})
    assert status == 403 and b"not this server" in body
    assert raw_request(console, "GET", "/", {"Host": f"evil.example:{port}"})[0] == 403
    pause = json.dumps({"action": "pause"}).encode()
    hdr = {**ok, "Content-Type": "application/json", "Origin": "http://evil.example"}
    status, body = raw_request(console, "POST", "/api/control", hdr, pause)
    assert status == 403 and b"origin" in body and not console.control.paused
    hdr["Origin"] = f"http://127.0.0.1:{port}"
    assert raw_request(console, "POST", "/api/control", hdr, pause)[0] == 200
    assert console.control.paused


def test_an_operator_token_guards_the_api(store_path):
    token = "a-long-operator-token"
    with ConsoleServer(store_path, control=RunControl(), token=token) as server:
        status, data = call(server, "GET", "/api/status", ctype=None)
        assert status == 401 and "token" in data["error"]
        assert get(server, "/")[0] == 200  # the page itself holds no data
        req = urllib.request.Request(server.url + "api/status")
        req.add_header("Authorization", f"Bearer {token}")
        with urllib.request.urlopen(req, timeout=5) as r:
            assert json.loads(r.read())["control"]["state"] == "running"
        bad = urllib.request.Request(server.url + "api/control", method="POST",
                                     data=b'{"action": "stop"}')  # fmt: skip
        bad.add_header("Content-Type", "application/json")
        bad.add_header("Authorization", "Bearer wrong-token-wrong-token")
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(bad, timeout=5)
        assert exc.value.code == 401 and not server.control.stopped


def test_binding_beyond_loopback_needs_a_token(store_path):
    from rapid.errors import ValidationError

    with pytest.raises(ValidationError, match="operator token"):
        ConsoleServer(store_path, host="0.0.0.0")
    with pytest.raises(ValidationError, match="16 characters"):
        ConsoleServer(store_path, token="short")


def _raw_socket(server, data: bytes, half_close: bool = True) -> bytes:
    """Send raw bytes, close the writing side, read the whole reply."""
    host, port = server.host, server.port
    with socket.create_connection((host, port), timeout=5) as s:
        s.sendall(data)
        if half_close:
            s.shutdown(socket.SHUT_WR)
        chunks = []
        while chunk := s.recv(65536):
            chunks.append(chunk)
    return b"".join(chunks)


@pytest.mark.parametrize(
    ("head", "body", "status", "word"),
    [
        ("POST /api/control", b"x", 400, "bad HTTP request"),  # Content-Length: -1
        ("POST /api/control", b"[" * 60_000, 400, "nested deeper"),  # refused before parsing
        ("POST /api/control", b'{"action": "pause"\xff}', 400, "not UTF-8"),
        ("POST /api/control", b'{"action": "pause",}', 400, "not JSON"),
        ("POST /api/control", b'{"action": "pause", "extra": 1}', 400, "unknown field"),
        ("GET /api/events?since=99999999999999999999999", b"", 400, "since must be in"),
        ("GET /api/control", b"", 405, "not allowed"),
        ("POST /api/status", b"{}", 405, "not allowed"),
        ("PUT /api/control", b"{}", 405, "not allowed"),
        ("DELETE /api/requests/1", b"", 405, "not allowed"),
        ("TRACE /api/status", b"", 405, "not allowed"),
        ("PROPFIND /api/status", b"", 405, "not allowed"),
        ("get /api/status", b"", 405, "not allowed"),  # methods are case-sensitive
        ("PATCH /api/nothing", b"{}", 404, "no route"),
    ],
)
def test_hostile_requests_get_a_json_error_and_change_nothing(console, head, body, status, word):
    port = console.port
    method, path = head.split()
    length = {"bad HTTP request": "-1"}.get(word, str(len(body)))
    request = (
        f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {length}\r\nConnection: close\r\n\r\n"
    ).encode() + body
    reply = _raw_socket(console, request, half_close=False)
    head_line, _, rest = reply.partition(b"\r\n")
    assert head_line.split()[1] == str(status).encode(), reply[:300]
    headers, _, payload = rest.partition(b"\r\n\r\n")
    assert b"content-type: application/json" in headers.lower()
    assert word in json.loads(payload)["error"]
    assert not console.control.paused and not console.control.stopped
    if status == 405:
        assert b"allow: " in headers.lower()


def test_a_body_cut_short_changes_nothing(console):
    """The client sends 18 of 100 bytes and hangs up: nothing is acted on (the connection is
    closed; a reply, if one gets out, is a JSON 400)."""
    request = (
        f"POST /api/control HTTP/1.1\r\nHost: 127.0.0.1:{console.port}\r\n"
        "Content-Type: application/json\r\nContent-Length: 100\r\n\r\n"
    ).encode() + b'{"action":"pause"}'
    reply = _raw_socket(console, request)
    assert reply == b"" or reply.split()[1] == b"400"
    assert not console.control.paused and not console.control.stopped


def test_an_answer_racing_a_stop_is_either_taken_or_refused(store_path):
    """Whatever the order, what the page is told and what the cell got agree."""
    from rapid.errors import ValidationError

    for _ in range(20):
        control = RunControl()
        op = WebOperator(control=control)
        got = {}
        t = threading.Thread(target=lambda op=op, got=got: got.setdefault("a", op.request("x")))
        t.start()
        deadline = time.monotonic() + 5
        while not op.pending() and time.monotonic() < deadline:
            time.sleep(0.001)
        [req] = op.pending()
        control.stop()
        try:
            op.answer(req.id, "done")
            accepted = True
        except ValidationError:
            accepted = False
        t.join(timeout=5)
        assert got["a"] == ("done" if accepted else "")
    # once stopped, nobody is asked
    assert op.request("anything else") == "" and op.pending() == []


def test_cached_views_answer_pipelined_split_and_keep_alive_requests(console):
    """The fast path for the main views (one write from the cache) and h11 agree on what a
    client gets: requests pipelined in one write, one split over two writes, and several on one
    keep-alive connection are each answered once, whole."""
    host = f"Host: 127.0.0.1:{console.port}\r\n"
    one = f"GET /api/status HTTP/1.1\r\n{host}\r\n".encode()
    with socket.create_connection(("127.0.0.1", console.port), timeout=5) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # each send its own segment
        s.sendall(one + f"GET /api/requests HTTP/1.1\r\n{host}\r\n".encode())  # pipelined
        s.sendall(one[:10])  # a request split over two sends
        s.sendall(one[10:])
        s.sendall(one)  # and again on the same connection
        reader = s.makefile("rb")
        docs = []
        for _ in range(4):  # each answer whole: status line, headers, Content-Length bytes
            assert reader.readline().startswith(b"HTTP/1.1 200")
            length = None
            while (line := reader.readline()) not in (b"\r\n", b""):
                name, _, value = line.partition(b":")
                if name.strip().lower() == b"content-length":
                    length = int(value)
            docs.append(json.loads(reader.read(length)))
    assert ["plan" in d for d in docs] == [True, False, True, True]  # status, requests, ...
