"""The append-only event log and the detections table."""

from __future__ import annotations

import math
import sqlite3

import pytest

from rapid.errors import StoreError, ValidationError
from rapid.store import Store


def test_events_are_append_only(store) -> None:
    seq = store.append_event("skill.scan.started", {"poses": 12}, actor="skill:scan")
    conn = sqlite3.connect(store.path)
    try:
        for sql in ("UPDATE events SET kind='x' WHERE seq=?", "DELETE FROM events WHERE seq=?"):
            with pytest.raises(sqlite3.IntegrityError, match="append-only"):
                conn.execute(sql, (seq,))
        conn.rollback()
    finally:
        conn.close()
    (ev,) = store.events(kind="skill.scan.started")
    assert ev.seq == seq and ev.data == {"poses": 12} and ev.actor == "skill:scan"


def test_event_queries(store) -> None:
    first = store.events()[-1].seq
    seqs = store.append_events(
        [
            {"kind": "skill.scan.pose", "data": {"i": 0}},
            {"kind": "skill.scan.pose", "data": {"i": 1}, "part_id": "s02.nut01"},
            {"kind": "skill.unscrew.sample", "data": {"a": 1.5}},
        ]
    )
    assert seqs == [first + 1, first + 2, first + 3]
    assert [e.data["i"] for e in store.events(kind="skill.scan.pose")] == [0, 1]
    assert len(store.events(kind="skill.")) == 3
    assert [e.seq for e in store.events(since_seq=first + 1)] == seqs[1:]
    assert [e.seq for e in store.events(part_id="s02.nut01")] == [seqs[1]]
    assert len(store.events(limit=2)) == 2


@pytest.mark.parametrize(
    ("kind", "data"),
    [
        ("", {}),
        ("Part.Removed", {}),
        ("part removed", {}),
        ("part..removed", {}),
        ("x" * 101, {}),
        ("ok.kind", {"v": math.nan}),
        ("ok.kind", {"v": object()}),
        ("ok.kind", [1, 2]),
    ],
)
def test_bad_events_are_refused_and_nothing_is_written(store, kind, data) -> None:
    n = len(store.events())
    with pytest.raises(ValidationError):
        store.append_event(kind, data)
    assert len(store.events()) == n


def test_a_bad_event_in_a_batch_writes_none_of_it(store) -> None:
    n = len(store.events())
    with pytest.raises(ValidationError):
        store.append_events([{"kind": "a.b"}, {"kind": "a.c"}, {"kind": "BAD"}])
    with pytest.raises(ValidationError, match="unknown field"):
        store.append_events([{"kind": "a.b", "colour": 1}])
    assert len(store.events()) == n


def test_detections(store) -> None:
    ids = store.add_detections(
        [
            {"label": "nut", "score": 0.93, "centroid": {"x": 0.1, "y": 0.5, "z": 0.16},
             "box_2d": [10, 20, 40, 52], "extent_m": {"x": 0.02, "y": 0.02, "z": 0.01}},
            {"label": "Screw", "score": 0.41, "frame": "world", "centroid": {"x": 1, "y": 0, "z": 0.9},
             "image_ref": "scan/0003.png", "meta": {"model": "yolo-world-x"}},
        ]
    )  # fmt: skip
    assert len(ids) == 2
    got = store.detections(plan_id="ioniq5")
    assert [d.label for d in got] == ["nut", "Screw"]
    assert got[0].record.box_2d == (10, 20, 40, 52) and got[0].record.extent_m.x == 0.02
    assert got[1].record.frame == "world" and got[1].record.meta == {"model": "yolo-world-x"}
    assert [d.id for d in store.detections(label="screw")] == [ids[1]]
    store.reject_detection(ids[1], "duplicate of a nut", actor="ana")
    assert [d.id for d in store.detections()] == [ids[0]]
    rejected = store.detections(include_rejected=True)[1]
    assert rejected.rejected and rejected.record.reject_reason == "duplicate of a nut"
    assert store.events(kind="detection.rejected")[0].data["detection_id"] == ids[1]
    with pytest.raises(StoreError):
        store.reject_detection(999, "x")


@pytest.mark.parametrize(
    "bad",
    [
        {"label": "", "score": 0.5, "centroid": {"x": 0, "y": 0, "z": 0}},
        {"label": "nut", "score": 1.5, "centroid": {"x": 0, "y": 0, "z": 0}},
        {"label": "nut", "score": 0.5, "centroid": {"x": math.inf, "y": 0, "z": 0}},
        {
            "label": "nut",
            "score": 0.5,
            "centroid": {"x": 0, "y": 0, "z": 0},
            "box_2d": [5, 5, 1, 1],
        },
        {"label": "nut", "score": 0.5},
        {"label": "nut", "score": 0.5, "centroid": {"x": 0, "y": 0, "z": 0}, "colour": "red"},
    ],
)
def test_bad_detections_are_refused_as_a_batch(store, bad) -> None:
    good = {"label": "nut", "score": 0.5, "centroid": {"x": 0, "y": 0, "z": 0}}
    with pytest.raises(ValidationError, match=r"^\[1\]"):
        store.add_detections([good, bad])
    assert store.detections(include_rejected=True) == []


def test_detection_for_unknown_part_is_refused(store) -> None:
    with pytest.raises(StoreError, match="unknown part"):
        store.add_detections(
            [{"label": "nut", "score": 0.5, "centroid": {"x": 0, "y": 0, "z": 0}, "part_id": "zz"}]
        )
    assert store.detections() == []


def test_detections_before_any_plan(tmp_path) -> None:
    with Store.open(tmp_path / "empty.sqlite") as s:
        (i,) = s.add_detections(
            [{"label": "nut", "score": 0.5, "centroid": {"x": 0, "y": 0, "z": 0}}]
        )
        assert s.detections()[0].id == i and s.detections()[0].plan_id is None


def test_not_a_store(tmp_path) -> None:
    bad = tmp_path / "junk.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a usable store"):
        Store.open(bad)
    with pytest.raises(StoreError, match="no store there"):
        Store.open(tmp_path / "missing.sqlite", readonly=True)
    s = Store.open(tmp_path / "ok.sqlite")
    s.close()
    with pytest.raises(StoreError, match="closed"):
        s.plan_ids()
