"""The store: import/export, queries, the state machine, evidence and overrides."""

from __future__ import annotations

import sqlite3

import pytest

from rapid.errors import (
    EvidenceRequiredError,
    PlanError,
    StateTransitionError,
    StoreError,
    ValidationError,
)
from rapid.geometry import Pose
from rapid.plan import Part, PartState
from rapid.store import TRANSITIONS, Evidence, Store
from rapid.store.states import check_transition

S = PartState


def test_import_export_round_trip_is_equal(store, ioniq5_plan) -> None:
    assert store.plan_ids() == ["ioniq5"]
    assert store.export_plan() == ioniq5_plan
    assert store.export_plan("ioniq5").to_json() == ioniq5_plan.to_json()


def test_round_trip_after_reopening(tmp_path, ioniq5_plan) -> None:
    path = tmp_path / "s.sqlite"
    with Store.open(path) as s:
        s.import_plan(ioniq5_plan)
    with Store.open(path, readonly=True) as s:
        assert s.export_plan() == ioniq5_plan
        with pytest.raises(StoreError, match="read-only"):
            s.append_event("x.y")


def test_store_is_wal_with_foreign_keys(store) -> None:
    conn = sqlite3.connect(store.path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    assert store.summary()["journal_mode"] == "wal"
    assert store.integrity_check() == "ok"
    # foreign keys are enforced: a detection cannot point at a part that does not exist
    with pytest.raises(sqlite3.IntegrityError):
        store._c().execute(
            "INSERT INTO detections(plan_id, part_id, label, score, frame, x, y, z, created_at) "
            "VALUES ('ioniq5', 'nope', 'nut', 0.5, 'battery', 0, 0, 0, 0)"
        )


def test_duplicate_import_is_refused_and_changes_nothing(store, ioniq5_plan) -> None:
    before = (store.summary(), len(store.events()))
    with pytest.raises(StoreError, match="already in"):
        store.import_plan(ioniq5_plan)
    assert (store.summary(), len(store.events())) == before
    # under another id it is a second, independent plan
    assert store.import_plan(ioniq5_plan, plan_id="ioniq5-b") == "ioniq5-b"
    assert store.export_plan("ioniq5-b").id == "ioniq5-b"
    with pytest.raises(StoreError, match="several plans"):
        store.parts()


def test_queries_by_step_label_state(store) -> None:
    assert len(store.parts(step="s02")) == 68
    assert len(store.parts(step="s02", label="NUT ")) == 27
    assert len(store.parts(label="screw")) == 41
    assert len(store.parts(kind="screw")) == 8 + 41 + 80
    assert len(store.parts(state="pending")) == 235
    assert len(store.parts(step="s01", registered=False)) == 1
    assert [p.id for p in store.parts(step="s01")][:2] == ["s01.large_screw01", "s01.large_screw02"]
    store.record_outcome("s02.nut01", "skipped", reason="test")
    assert [p.id for p in store.parts(state=["skipped", "failed"])] == ["s02.nut01"]
    assert store.counts()["s02"] == {"pending": 67, "skipped": 1}
    assert store.counts()["s11"] == {}
    with pytest.raises(ValueError):
        store.parts(state="gone")
    with pytest.raises(StoreError, match="no part 'zz'"):
        store.part("zz")
    with pytest.raises(StoreError, match="no plan 'zz'"):
        store.parts("zz")


def test_removal_without_evidence_is_refused(store) -> None:
    store.begin_attempt("s02.nut01")
    events_before = len(store.events())
    for bad in (None, {}, "it is gone", {"sensor": "camera", "skill": "x"}):
        with pytest.raises(EvidenceRequiredError):
            store.mark_removed("s02.nut01", bad)
    # a post-check that failed is not evidence; neither is a profile without breakaway
    with pytest.raises(EvidenceRequiredError, match="post_check.passed is false"):
        store.mark_removed(
            "s02.nut01",
            {"sensor": "camera", "skill": "x", "post_check": {"method": "camera", "passed": False}},
        )
    with pytest.raises(EvidenceRequiredError, match="no breakaway"):
        store.mark_removed(
            "s02.nut01",
            {
                "sensor": "nutrunner_current",
                "skill": "unscrew",
                "current_profile": {
                    "samples": 10, "duration_s": 1, "peak_a": 1, "mean_a": 1, "final_a": 1,
                    "breakaway": False, "free_spin": False,
                },
            },
        )  # fmt: skip
    with pytest.raises(EvidenceRequiredError):
        store.record_outcome("s02.nut01", "removed", reason="trust me")
    assert store.part("s02.nut01").state == S.ATTEMPTING
    assert len(store.events()) == events_before  # refusals change nothing


def test_removal_needs_an_attempt(store, evidence) -> None:
    with pytest.raises(EvidenceRequiredError, match="only an attempted part"):
        store.mark_removed("s02.nut02", evidence)
    assert store.part("s02.nut02").state == S.PENDING


def test_removal_with_evidence_is_logged(store, evidence) -> None:
    run = store.start_run(meta={"strategy": "taught"})
    store.begin_attempt("s02.screw05", run_id=run, actor="skill:unscrew")
    sp = store.mark_removed("s02.screw05", evidence, run_id=run, actor="skill:unscrew")
    assert sp.state == S.REMOVED and sp.part.is_removed and sp.attempts == 1
    ev = store.events(part_id="s02.screw05", kind="part.removed")
    assert len(ev) == 1 and ev[0].run_id == run
    assert Evidence.model_validate(ev[0].data["evidence"]) == evidence
    # never attempted again, never removed twice
    with pytest.raises(StateTransitionError, match="never attempted again"):
        store.begin_attempt("s02.screw05")
    with pytest.raises(StateTransitionError):
        store.mark_removed("s02.screw05", evidence)
    assert store.export_plan().part("s02.screw05").is_removed


def test_override_records_who_and_why(store) -> None:
    sp = store.override(
        "s02.nut03", "removed", operator="Ana Ruiz", reason="removed by hand, stuck thread"
    )
    assert sp.state == S.REMOVED
    (ev,) = store.events(kind="part.override")
    assert ev.part_id == "s02.nut03" and ev.actor == "Ana Ruiz"
    assert ev.data == {
        "from": "pending",
        "to": "removed",
        "operator": "Ana Ruiz",
        "reason": "removed by hand, stuck thread",
    }
    # an override is the only way back out of removed
    store.override("s02.nut03", "pending", operator="Ana Ruiz", reason="check found it still there")
    assert store.part("s02.nut03").state == S.PENDING
    for who, why in (("", "x"), ("  ", "x"), ("ana", ""), ("ana", "   ")):
        with pytest.raises(ValidationError):
            store.override("s02.nut04", "removed", operator=who, reason=why)
    assert store.part("s02.nut04").state == S.PENDING


def test_retry_after_failure_counts_attempts(store, evidence) -> None:
    store.begin_attempt("s02.nut05")
    store.record_outcome("s02.nut05", "failed", reason="no engagement", data={"current_a": 0.1})
    assert store.part("s02.nut05").state == S.FAILED
    store.begin_attempt("s02.nut05")
    store.record_outcome("s02.nut05", "needs_human", reason="cross-threaded")
    store.begin_attempt("s02.nut05")
    sp = store.mark_removed("s02.nut05", evidence)
    assert sp.attempts == 3
    kinds = [e.kind for e in store.events(part_id="s02.nut05")]
    assert kinds == [
        "part.attempt_started", "part.outcome", "part.attempt_started", "part.outcome",
        "part.attempt_started", "part.removed",
    ]  # fmt: skip
    assert store.events(part_id="s02.nut05", kind="part.outcome")[0].data["current_a"] == 0.1


@pytest.mark.parametrize("current", list(S))
@pytest.mark.parametrize("target", list(S))
def test_transition_table(current, target) -> None:
    if target == S.REMOVED and current == S.ATTEMPTING:
        check_transition("p", current, target)  # allowed, and the store then demands evidence
    elif target == S.REMOVED and current != S.REMOVED:
        with pytest.raises(EvidenceRequiredError, match="only an attempted part"):
            check_transition("p", current, target)
    elif target in TRANSITIONS[current]:
        check_transition("p", current, target)
    else:
        with pytest.raises(StateTransitionError, match="not allowed"):
            check_transition("p", current, target)


def test_state_machine_shape() -> None:
    assert TRANSITIONS[S.REMOVED] == frozenset()
    assert S.ATTEMPTING in TRANSITIONS[S.FAILED] and S.ATTEMPTING in TRANSITIONS[S.NEEDS_HUMAN]
    assert all(S.REMOVED not in v for k, v in TRANSITIONS.items() if k != S.ATTEMPTING)


def test_refused_transitions_through_the_store(store) -> None:
    with pytest.raises(StateTransitionError):
        store.record_outcome("s02.nut06", "failed", reason="never attempted")
    with pytest.raises(StateTransitionError):
        store.record_outcome("s02.nut06", "attempting", reason="x")
    with pytest.raises(ValidationError):
        store.record_outcome("s02.nut06", "skipped", reason="  ")
    store.record_outcome("s02.nut06", "skipped", reason="unreachable")
    with pytest.raises(StateTransitionError):
        store.begin_attempt("s02.nut06")
    store.record_outcome("s02.nut06", "pending", reason="second pass")
    assert store.begin_attempt("s02.nut06").state == S.ATTEMPTING


def test_register_and_add_parts(store) -> None:
    pose = Pose.from_xyz(0.3, 0.1, 0.02)
    det = store.add_detections(
        [
            {
                "label": "busbar",
                "score": 0.91,
                "frame": "battery",
                "centroid": {"x": 0.3, "y": 0.1, "z": 0.02},
            }
        ]
    )
    sp = store.register_part("s04.busbar01", pose, confidence=0.91, detection_id=det[0])
    assert sp.pose == pose and sp.part.source.value == "vision" and sp.state == S.PENDING
    assert store.detections(part_id="s04.busbar01")[0].id == det[0]
    (ev,) = store.events(kind="part.registered")
    assert ev.data["previous_pose"] is None and ev.data["detection_id"] == det[0]
    with pytest.raises(ValidationError, match="unit length"):
        store.register_part("s04.busbar02", {"position": [0, 0, 0], "orientation": {"w": 3.0}})
    with pytest.raises(ValidationError, match="confidence"):
        store.register_part("s04.busbar02", pose, confidence=float("nan"))
    # a part a scan found that the plan did not hold
    new = Part(id="s11.m14_01", label="M14 screw", kind="screw", pose=pose, source="vision")
    assert store.add_part("s11", new, reason="found by scan").step_id == "s11"
    assert store.counts()["s11"] == {"pending": 1}
    with pytest.raises(StoreError, match="already exists"):
        store.add_part("s11", new, reason="again")
    with pytest.raises(StoreError, match="no step"):
        store.add_part("s99", Part(id="zz", label="x"), reason="x")
    with pytest.raises(PlanError):
        store.add_part("s11", {"id": "bad id", "label": "x"}, reason="x")
    with pytest.raises(StateTransitionError):
        store.add_part("s11", Part(id="zz", label="x", is_removed=True), reason="x")
    exported = store.export_plan()
    assert (
        exported.part("s04.busbar01").pose == pose
        and exported.part("s11.m14_01").label == "M14 screw"
    )


def test_recover_interrupted(store, evidence) -> None:
    run = store.start_run()
    store.begin_attempt("s02.nut07", run_id=run)
    store.begin_attempt("s02.nut08", run_id=run)
    store.mark_removed("s02.nut08", evidence, run_id=run)
    assert store.recover_interrupted() == ["s02.nut07"]
    assert store.part("s02.nut07").state == S.PENDING
    assert store.part("s02.nut08").state == S.REMOVED
    assert store.run(run).status.value == "interrupted"
    assert store.recover_interrupted() == []


def test_runs(store) -> None:
    run = store.start_run(meta={"strategy": "vision"})
    assert store.set_run_status(run, "paused").status.value == "paused"
    assert store.set_run_status(run, "running").status.value == "running"
    done = store.end_run(run, "completed")
    assert done.ended_at is not None and done.meta == {"strategy": "vision"}
    with pytest.raises(StateTransitionError):
        store.end_run(run, "failed")
    with pytest.raises(StoreError):
        store.run(999)
    other = store.import_plan(store.export_plan(), plan_id="other")
    with pytest.raises(StoreError, match="belongs to plan"):
        store.begin_attempt("s02.nut01", plan_id=other, run_id=store.start_run("ioniq5"))
    assert [r.id for r in store.runs("ioniq5")] == [run, run + 1]
