"""The step review through the console's API on a real socket and a real SQLite store: a step
waits until approved; a rejected detection sets its part aside; an added fastener joins the step;
every action names the operator; a bad action changes nothing."""

from __future__ import annotations

import json
import threading
import urllib.error
import urllib.request

import pytest

from rapid.cell.spec import CellSpec
from rapid.hmi import ConsoleServer
from rapid.plan.templates import ioniq5
from rapid.skills.control import RunControl
from rapid.skills.review import StepReview
from rapid.store.store import Store

OPERATOR = "A. Jensen"


@pytest.fixture
def desk(tmp_path):
    path = tmp_path / "rapid.sqlite"
    spec = CellSpec.default()
    store = Store.open(path)
    store.import_plan(ioniq5(spec), actor="test")
    parts = store.parts(step="s01")
    det_ids = store.add_detections(
        [{"label": "screw", "score": 0.9, "frame": "world", "centroid": {"x": 1, "y": 0, "z": 0.8},
          "part_id": p.id} for p in parts[:2]]
        + [{"label": "screw", "score": 0.4, "frame": "world", "centroid": {"x": 1, "y": 0.3, "z": 0.8}}],
        actor="scan",
    )  # fmt: skip
    control = RunControl()
    review = StepReview(store, store.plan_ids()[0], spec=spec, control=control)
    with ConsoleServer(path, control=control, review=review, spec=spec) as server:
        ns = type("Desk", (), {})()
        ns.server, ns.store, ns.review, ns.control = server, store, review, control
        ns.parts, ns.dets = [p.id for p in parts], det_ids
        yield ns
    store.close()


def post(server, path, body):
    req = urllib.request.Request(server.url.rstrip("/") + path, data=json.dumps(body).encode(),
                                 method="POST", headers={"Content-Type": "application/json"})  # fmt: skip
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def waiting(desk, ids):
    got = {}
    t = threading.Thread(
        target=lambda: got.setdefault("ids", desk.review.wait_for_approval("s01", ids)),
        daemon=True,
    )
    t.start()
    while desk.review.pending() is None and t.is_alive():
        t.join(0.01)
    return t, got


def test_nothing_to_review_is_a_conflict(desk):
    s = desk.server
    assert post(s, "/api/review/s01/approve", {"operator": OPERATOR})[0] == 409
    assert post(s, "/api/review/reject", {"detection_id": desk.dets[0], "operator": OPERATOR,
                                          "reason": "x"})[0] == 409  # fmt: skip
    assert post(s, "/api/review/add", {"step": "s01", "position": [0.1, 0.1],
                                       "operator": OPERATOR, "reason": "x"})[0] == 409  # fmt: skip


def test_reject_add_then_approve(desk):
    s, store = desk.server, desk.store
    t, got = waiting(desk, desk.parts)
    s.state.refresh()  # the views follow within WATCH_S; the test reads them now
    status = json.loads(urllib.request.urlopen(s.url + "api/review", timeout=5).read())
    assert status["pending"]["step_id"] == "s01"
    code, out = post(s, "/api/review/reject", {"detection_id": desk.dets[0], "operator": OPERATOR,
                                               "reason": "a reflection"})  # fmt: skip
    assert code == 200 and out["skipped"] == desk.parts[0]
    assert store.part(desk.parts[0]).state.value == "skipped"
    code, out = post(s, "/api/review/add", {"step": "s01", "position": [0.432, 0.218],
                                            "operator": OPERATOR, "reason": "missed"})  # fmt: skip
    assert code == 200 and out["part_id"] == "s01.added01"
    added = store.part("s01.added01")
    assert added.state.value == "pending" and added.part.source.value == "manual"
    assert t.is_alive()  # still waiting
    code, out = post(s, "/api/review/s01/approve", {"operator": OPERATOR})
    assert code == 200 and out["decision"] == "approved"
    t.join(5)
    assert got["ids"] == [*desk.parts[1:], "s01.added01"]
    [approved] = store.events(kind="step.approved")
    assert approved.actor == OPERATOR
    # every operator action is theirs; none is a removal
    acts = store.events(kind="part.") + store.events(kind="detection.")
    mine = [e for e in acts if e.actor == OPERATOR]
    assert {e.kind for e in mine} == {"part.override", "part.added", "detection.rejected"}
    assert not store.parts(state="removed")


@pytest.mark.parametrize(
    ("path", "body", "status", "word"),
    [
        ("/api/review/reject", {"detection_id": 99999, "reason": "x"}, 400, "no detection"),
        ("/api/review/reject", {"detection_id": "1", "reason": "x"}, 400, "integer"),
        ("/api/review/reject", {"detection_id": 1, "reason": " "}, 400, "blank"),
        ("/api/review/reject", {"detection_id": 1}, 400, "text"),
        ("/api/review/add", {"step": "s01", "position": [40.0, 0.0], "reason": "x"}, 400, "in ["),
        ("/api/review/add", {"step": "s01", "position": [2.0, 2.0], "reason": "x"}, 400, "reach"),
        (
            "/api/review/add",
            {"step": "s01", "position": ["0.1", 0.1], "reason": "x"},
            400,
            "number",
        ),
        ("/api/review/add", {"step": "s01", "position": [0.1], "reason": "x"}, 400, "position"),
        ("/api/review/add", {"step": "s99", "position": [0.1, 0.1], "reason": "x"}, 404, "no step"),
        ("/api/review/add", {"step": "s01", "pixel": [1, 1], "reason": "x"}, 409, "frame"),
        (
            "/api/review/add",
            {"step": "s02", "position": [0.1, 0.1], "reason": "x"},
            409,
            "not waiting",
        ),
        ("/api/review/s01/approve", {"operator": "", "x": 1}, 400, "unknown field"),
        ("/api/review/s01/approve", {"operator": "  "}, 400, "blank"),
        ("/api/review/s02/approve", {}, 409, "not waiting"),
        ("/api/review/s01/decline", {}, 400, "text"),
    ],
)
def test_bad_review_actions_change_nothing(desk, path, body, status, word):
    store = desk.store
    t, got = waiting(desk, desk.parts)
    seq = store.last_event_seq()
    body = {"operator": OPERATOR, **body} if "operator" not in body else body
    code, out = post(desk.server, path, body)
    assert code == status and word in out["error"], out
    assert store.last_event_seq() == seq  # nothing recorded
    assert desk.review.pending() is not None and t.is_alive()
    desk.control.stop()  # a stop ends the wait: nothing approved
    t.join(5)
    assert got["ids"] is None
