"""The executor: order, pause / resume / stop, operator confirmations, resuming a run."""

from __future__ import annotations

import threading
import time

import pytest

from rapid.skills.control import StopRequested
from rapid.skills.executor import Executor
from rapid.skills.operator import ScriptedOperator
from rapid.skills.removal import ProgressEvent, RemovalProgress
from rapid.skills.results import Strategy
from rapid.twin.teach import teach_twin

STEP = "s01"  # 8 large screws (7 with a pose in the template)


def _taught(s):
    ids = [p.id for p in s.list_parts(step=STEP) if p.position_battery_m is not None]
    teach_twin(s, ids)
    return ids


def _attempts(s):
    return [e for e in s.store.events(kind="part.attempt_started")]


def test_runs_a_step_in_tsp_order_and_records_every_outcome(twin_session):
    s = twin_session()
    ids = _taught(s)
    rep = Executor(s, strategy=Strategy.TAUGHT, steps=[STEP], progress=False).run()
    assert rep.status == "completed"
    [st] = rep.steps
    assert set(st.removed_by_robot) | set(st.handed_to_operator) | set(st.failed) >= set(ids)
    assert len(st.removed_by_robot) >= 3
    # the rest are M10 screws tighter than the tool's stall latch (~48 N m): single-shot taught
    # records them failed with the stall signature, nothing is marked removed without evidence
    for o in rep.outcomes:
        if o.part_id not in ids:  # the template's 8th screw has no pose to teach
            assert o.signature.value == "not_found" and not o.removed
        elif not o.removed:
            assert o.signature.value == "stall" and o.state == "failed", o
            assert o.part_id in st.failed
    run = s.store.run(rep.run_id)
    assert run.status.value == "completed"
    # the visiting order is the sequencer's, not the plan's
    order = [e.part_id for e in _attempts(s)]
    assert order[0] == s.skills().tsp_order(ids)[0] or len(set(order)) == len(ids)


def test_pause_blocks_resume_continues_stop_ends(twin_session):
    s = twin_session()
    _taught(s)
    ex = Executor(s, strategy=Strategy.TAUGHT, steps=[STEP], progress=False)
    s.pause()
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("rep", ex.run()))
    th.start()
    try:
        deadline = time.monotonic() + 30
        while s.run_id is None:  # the run has started: its first checkpoint holds it
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.01)
        th.join(0.3)
        assert th.is_alive()  # blocked, not finished
        assert _attempts(s) == []  # paused before the first part: nothing attempted
        assert s.robot_state().paused
        s.resume()
        deadline = time.time() + 30
        while len(_attempts(s)) < 2 and time.time() < deadline:
            time.sleep(0.01)
    finally:
        s.stop()
        th.join(30)
    rep = out["rep"]
    assert rep.status == "stopped"
    assert s.store.run(rep.run_id).status.value == "stopped"
    n = len(_attempts(s))
    assert 2 <= n < 7
    assert not s.store.parts(state="attempting")  # nothing left half-way in the store
    pending = s.store.parts(step=STEP, state="pending")
    assert pending  # the rest waits for the next run


def test_high_voltage_step_waits_for_confirmation(twin_session):
    s = twin_session(operator=ScriptedOperator(answers=["no"]))
    rep = Executor(s, steps=["s03"], progress=False).run()
    assert rep.status == "stopped" and rep.steps[0].status == "declined"
    assert all(p.state == "pending" for p in s.list_parts(step="s03"))
    ev = s.store.events(kind="step.")
    assert [e.kind for e in ev] == ["step.declined"] and ev[0].data["step"] == "s03"
    assert s.safety.confirmation("s03") is None


def test_human_step_is_done_by_the_operator_on_confirmation(twin_session):
    op = ScriptedOperator(answers=["yes", "done"])
    s = twin_session(operator=op)
    rep = Executor(s, steps=["s03"], progress=False).run()
    assert rep.status == "completed", rep
    assert all(p.state == "removed" for p in s.list_parts(step="s03"))
    ov = s.store.events(kind="part.override")
    assert ov and all(e.data["operator"] == op.name for e in ov)
    assert len(op.asked) == 2 and "HIGH VOLTAGE" in op.asked[0]


def test_resume_after_an_interrupted_attempt(twin_session):
    s = twin_session()
    ids = _taught(s)
    run = s.store.start_run()
    s.store.begin_attempt(ids[0], run_id=run)  # a crash mid-attempt leaves it attempting
    rep = Executor(s, strategy=Strategy.TAUGHT, steps=[STEP], progress=False).run()
    assert rep.recovered == [ids[0]]
    assert s.store.run(run).status.value == "interrupted"
    assert s.store.part(ids[0]).state.value in ("removed", "needs_human", "failed")


def test_remove_many_reports_each_part_before_it_starts_and_after_its_outcome(twin_session):
    s = twin_session()
    ids = _taught(s)[:3]
    seen = []

    def on_progress(p: RemovalProgress) -> None:
        seen.append((p, len(_attempts(s))))

    outs = s.skills().remove_many(ids, Strategy.TAUGHT, on_progress=on_progress)
    first, _ = seen[0]
    assert first.event == ProgressEvent.ORDERED and first.total == 3
    starts = [(p, n) for p, n in seen if p.event == ProgressEvent.STARTING]
    dones = [(p, n) for p, n in seen if p.event == ProgressEvent.DONE]
    assert [p.part_id for p, _ in starts] == [p.part_id for p, _ in dones]
    assert [p.part_id for p, _ in dones] == [o.part_id for o in outs]
    for k, ((start, n_before), (done, n_after)) in enumerate(zip(starts, dones, strict=True)):
        assert start.done == k and done.done == k + 1 and n_after > n_before
        assert done.outcome is outs[k]
    assert dones[-1][0].removed == sum(o.removed for o in outs)


def test_a_stop_from_the_progress_callback_is_honoured_before_the_next_part(twin_session):
    s = twin_session()
    ids = _taught(s)[:3]

    def stop_at_the_second(p: RemovalProgress) -> None:
        if p.event == ProgressEvent.STARTING and p.done == 1:
            s.stop()

    with pytest.raises(StopRequested):
        s.skills().remove_many(ids, Strategy.TAUGHT, on_progress=stop_at_the_second)
    assert len({e.part_id for e in _attempts(s)}) == 1  # the second part was never attempted


def test_the_executor_drives_its_progress_bar_from_the_skills_loop(twin_session, capsys):
    s = twin_session()
    _taught(s)
    rep = Executor(s, strategy=Strategy.TAUGHT, steps=[STEP], progress=True).run()
    assert rep.status == "completed"
    out = capsys.readouterr().out
    n = len(rep.outcomes)
    assert f"{n}/{n}" in out and f"removed {len(rep.steps[0].removed_by_robot)}" in out


def test_one_scan_serves_the_fastener_steps_that_follow_it(twin_session):
    # s01 and s02 hold fasteners only (removing them uncovers nothing): s01's scan registers
    # both, and s02 starts without a scan of its own
    s = twin_session(camera=True, seed=0)
    rep = Executor(s, steps=["s01", "s02"], progress=False, max_parts=1).run()
    assert rep.status == "completed"
    scans = s.store.events(plan_id=s.plan_id, kind="skill.scan.done")
    assert [e.data["step"] for e in scans] == ["s01"]
    looked = set(scans[0].data["parts"])
    s02_posed = {p.id for p in s.store.parts(s.plan_id, step="s02") if p.pose is not None}
    assert len(s02_posed) == 68 and s02_posed <= looked
    assert set(rep.steps[0].removed_by_robot) <= looked  # s01's own (max_parts: the first)
    by_scan = {e.part_id for e in s.store.events(kind="part.registered") if e.actor == "scan"}
    s02 = {p.id for p in s.store.parts(s.plan_id, step="s02")}
    assert len(by_scan & s02) >= 60  # seen by s01's scan: s02's fasteners are registered too
    assert all(st.removed_by_robot for st in rep.steps)  # one part of each, on those poses


def test_a_scan_serves_later_steps_only_up_to_one_that_changes_the_scene(twin_session):
    s = twin_session()
    ex = Executor(s, progress=False)
    ex._run_steps = s.store.export_plan(s.plan_id).steps
    steps = {st.id: st for st in ex._run_steps}

    def parts(step):
        return s.store.parts(s.plan_id, step=step)

    s02 = [p.id for p in parts("s02")]
    assert ex._seen_with(steps["s01"], parts("s01")) == s02  # s02 next, fasteners only
    assert ex._seen_with(steps["s02"], parts("s02")) == []  # s03: the cover plate, a person's
    assert ex._seen_with(steps["s10"], parts("s10")) == []  # s11 empty, s12 a person's
    ex._run_steps = [steps["s01"]]  # a run of s01 alone scans for s01 alone
    assert ex._seen_with(steps["s01"], parts("s01")) == []
