"""The executor: runs a plan step by step on a `CellSession`, resumable after a crash.

    report = Executor(session, strategy=Strategy.SERVO_RETRY, steps=["s01", "s02"]).run()

Steps run in plan order; inside a robot step the parts go in TSP order (`order_tasks`), each
through the removal skills, every outcome recorded in the store with its evidence. A step with a
hazard does not start until the operator confirms (recorded by `rapid.skills.safety`); every part
goes through the safety policy before an attempt; a human-only step becomes a request
to the operator, and its parts are recorded removed only by the operator's confirmation (a logged
override naming them). Parts the skills hand over are requested from the operator one by one.

Resuming: `run()` first recovers the store (`Store.recover_interrupted`: an attempt cut short goes
back to pending, a run left running becomes interrupted), then skips every part already removed, so
a confirmed removal is never attempted again and no record is lost. Pause / resume / stop go
through `session.control` (the progress bar shows the state).

A device fault (`rapid.skills.device_guard`, installed by the main job): the guard has stopped the
moving devices; the part in progress goes back to pending, and the run is recorded `paused` with
the fault (`run.paused` event: device, endpoint, call, message); `report.fault` holds it. A later
run (`rapid run --resume`) closes the paused run (`interrupted`) and continues the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rapid.errors import RapidError
from rapid.plan.models import Actor
from rapid.skills.control import StopRequested
from rapid.skills.device_guard import DeviceFaultStop
from rapid.skills.removal import ProgressEvent, RemovalProgress
from rapid.skills.results import RemovalOutcome, Strategy
from rapid.skills.review import StepReview
from rapid.skills.safety import SafetyRefused

__all__ = ["Executor", "ExecutionReport", "StepReport"]


@dataclass
class StepReport:
    step_id: str
    name: str
    status: str  # done | skipped | declined | stopped | partial
    removed_by_robot: list[str] = field(default_factory=list)
    handed_to_operator: list[str] = field(default_factory=list)
    removed_by_operator: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    already_removed: list[str] = field(default_factory=list)
    sim_time_s: float = 0.0
    manual_time_s: float | None = None


@dataclass
class ExecutionReport:
    run_id: int
    status: str
    steps: list[StepReport] = field(default_factory=list)
    outcomes: list[RemovalOutcome] = field(default_factory=list)
    recovered: list[str] = field(default_factory=list)
    sim_time_s: float = 0.0
    scan: dict | None = None
    fault: dict | None = None
    """The device fault that paused the run (`FaultRecord.as_dict`), None when none did."""

    def as_dict(self) -> dict:
        return {
            "run_id": self.run_id,
            "status": self.status,
            "fault": self.fault,
            "sim_time_s": round(self.sim_time_s, 2),
            "recovered_after_crash": self.recovered,
            "scan": self.scan,
            "steps": [s.__dict__ for s in self.steps],
            "outcomes": [o.as_dict() for o in self.outcomes],
        }


class Executor:
    """Runs `steps` (default: all) of the session's plan with `strategy`.

    scan: scan before a vision-based step when some of its fasteners lack a vision pose.
    progress: show a progress bar (rich) on the terminal.
    review: the operator reviews each robot step after its scan (`rapid.skills.review`): the
    step starts only once approved, on the fasteners approved; declined, the run stops there.
    """

    def __init__(
        self,
        session,
        *,
        strategy: Strategy | str = Strategy.SERVO_RETRY,
        steps: list[str] | None = None,
        scan: bool = True,
        progress: bool = True,
        max_parts: int | None = None,
        review: StepReview | None = None,
    ) -> None:
        self.session = session
        self.strategy = Strategy(strategy)
        self.steps = steps
        self.scan = scan
        self.progress = progress
        self.max_parts = max_parts
        self.review = review

    def run(self) -> ExecutionReport:
        s = self.session
        store = s.store
        pid = s._pid()
        recovered = store.recover_interrupted(pid, actor="executor")
        plan = store.export_plan(pid)
        steps = [st for st in plan.steps if self.steps is None or st.id in self.steps]
        self._run_steps = steps
        run_id = store.start_run(pid, actor="executor", meta={"strategy": self.strategy.value,
                                 "steps": [st.id for st in steps], "resumed": recovered})  # fmt: skip
        s.run_id = run_id
        s.control.reset()
        report = ExecutionReport(run_id, "running", recovered=recovered)
        t0 = self._run_t0 = s.cell.clock.now()
        status = "completed"
        try:
            for st in steps:
                s.control.checkpoint()
                report.steps.append(self._step(st, report))
                if report.steps[-1].status == "declined":
                    status = "stopped"
                    break
        except DeviceFaultStop as exc:
            status = "paused"
            report.fault = exc.fault.as_dict()
        except StopRequested:
            status = "stopped"
        except SafetyRefused:
            status = "stopped"
            raise
        except RapidError:
            if not s.control.stopped:
                raise
            status = "stopped"  # a device cut short by the operator's stop: the stop, not a failure
        finally:
            report.sim_time_s = s.cell.clock.now() - t0
            report.status = status
            data = {"sim_time_s": round(report.sim_time_s, 2)}
            if status == "paused":  # open until a resumed job closes it
                store.set_run_status(run_id, "paused", actor="executor",
                                     data={**data, "fault": report.fault},
                                     sim_time_s=report.sim_time_s)  # fmt: skip
            else:
                store.end_run(run_id, status, actor="executor", data=data,
                              sim_time_s=report.sim_time_s)  # fmt: skip
        return report

    # ---- one step -----------------------------------------------------------------------------
    def _step(self, st, report: ExecutionReport) -> StepReport:
        s = self.session
        store = s.store
        parts = store.parts(s.plan_id, step=st.id)
        rep = StepReport(st.id, st.name, "done", manual_time_s=st.manual_time_s)
        rep.already_removed = [p.id for p in parts if p.state.value == "removed"]
        todo = [p for p in parts if p.state.value not in ("removed", "skipped")]
        if self.max_parts is not None:
            todo = todo[: self.max_parts]
        if not todo:
            rep.status = "skipped"
            return rep
        t0 = s.cell.clock.now()
        # a hazardous step: the safety policy asks and records the answer (step.confirmed)
        if st.hazards and s.safety.ask(s.operator, st.id, run_id=s.run_id) is None:
            rep.status = "declined"
            return rep
        if st.actor == Actor.HUMAN or not any(p.part.is_fastener for p in todo):
            self._human_step(st, todo, rep)
        else:
            fasteners = [p for p in todo if p.part.is_fastener]
            others = [p for p in todo if not p.part.is_fastener]
            if self.scan and self.strategy != Strategy.TAUGHT:
                # a pose from the template (even one the template calls "vision") is nominal:
                # scan unless every fastener was registered by a scan of this store, or a scan
                # of this store already looked for it and finished (a resumed job does not
                # scan again what the interrupted one scanned: it would see another pack)
                scanned = {e.part_id for e in store.events(plan_id=s.plan_id, kind="part.registered")
                           if e.actor == "scan"}  # fmt: skip
                done = store.events(plan_id=s.plan_id, kind="skill.scan.done")
                for e in done:
                    scanned.update(e.data.get("parts", ()))
                need = [p for p in fasteners if p.id not in scanned]
                if any(e.data.get("step") == st.id for e in done):
                    need = []  # this step's scan finished: what it did not see, it did not see
                if need:
                    ids = [p.id for p in fasteners] + self._seen_with(st, parts)
                    res = s.scan(step=st.id, parts=ids)
                    report.scan = res.as_dict()
            ids = [p.id for p in fasteners]
            if self.review is not None:
                ids = self.review.wait_for_approval(st.id, ids, run_id=s.run_id)
                if ids is None:
                    rep.status = "declined"
                    return rep
            outcomes = self._remove(st, ids)
            report.outcomes.extend(outcomes)
            for o in outcomes:
                if o.removed:
                    rep.removed_by_robot.append(o.part_id)
                elif o.handed_to_operator:
                    rep.handed_to_operator.append(o.part_id)
                    if self._operator_removes(o.part_id, o.reason):
                        rep.removed_by_operator.append(o.part_id)
                else:
                    rep.failed.append(o.part_id)
            if others:
                self._human_step(st, others, rep)
        rep.sim_time_s = s.cell.clock.now() - t0
        if rep.failed:
            rep.status = "partial"
        return rep

    def _seen_with(self, st, parts) -> list[str]:
        """The pending fasteners of the run's steps right after `st` that its scan registers
        too: while `st` and the robot steps after it hold fasteners only, removing them uncovers
        nothing, so those steps start from the scene this scan sees (one scan instead of one a
        step); the first step that is not (a human's, a cover) ends them."""
        store, plan_id = self.session.store, self.session.plan_id
        if any(not p.part.is_fastener for p in parts):
            return []
        steps = self._run_steps
        out: list[str] = []
        for nxt in steps[steps.index(st) + 1 :]:
            nxt_parts = store.parts(plan_id, step=nxt.id)
            if nxt.actor != Actor.ROBOT or any(not p.part.is_fastener for p in nxt_parts):
                break
            out += [p.id for p in nxt_parts if p.state.value not in ("removed", "skipped")]
        return out

    def _progress(self, show=None):
        """The removal loop's callback: the bar (when shown), and after each part the run's cell
        time so far in the store, kept if the process dies before the run ends."""
        s = self.session

        def on_progress(p: RemovalProgress) -> None:
            if show is not None:
                show(p)
            if p.event == ProgressEvent.DONE and s.run_id is not None:
                s.store.update_run(s.run_id, sim_time_s=s.cell.clock.now() - self._run_t0)

        return on_progress

    def _remove(self, st, ids: list[str]) -> list[RemovalOutcome]:
        """The skills' removal loop (through the session's safety policy), its progress on the
        bar (paused shown before the pause)."""
        s = self.session
        if not self.progress:
            return s.remove_parts(ids, self.strategy, on_progress=self._progress())
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[state]}"),
            transient=False,
        )
        task = bar.add_task(f"step {st.id}", total=len(ids), state="")

        def show(p: RemovalProgress) -> None:
            if p.second_pass:
                return
            if p.event == ProgressEvent.ORDERED:
                bar.update(task, total=p.total)
            elif p.event == ProgressEvent.STARTING and s.control.paused:
                bar.update(task, state="paused")
            elif p.event == ProgressEvent.DONE:
                bar.update(
                    task, advance=1, state=f"removed {p.removed}, sim {s.sim_time_s():.0f} s"
                )

        bar.start()
        try:
            return s.remove_parts(ids, self.strategy, on_progress=self._progress(show))
        finally:
            bar.stop()

    def _operator_removes(self, part_id: str, why: str) -> bool:
        s = self.session
        sp = s.store.part(part_id, s.plan_id)
        pos = sp.pose.position if sp.pose is not None else None
        where = "" if pos is None else f" at ({pos.x:.3f}, {pos.y:.3f}) m on the pack"
        ok = s.operator.confirm(
            f"please remove {part_id} ({sp.label}){where} by hand; the robot could not ({why}). "
            "Answer 'done' when it is out"
        )
        if ok:
            s.store.override(part_id, "removed", operator=s.operator.name,
                             reason="removed by hand after the robot handed it over",
                             plan_id=s.plan_id, run_id=s.run_id)  # fmt: skip
        return ok

    def _human_step(self, st, parts, rep: StepReport) -> None:
        s = self.session
        ok = s.operator.confirm(
            f"step {st.id}: {st.description or st.name} ({len(parts)} part(s): "
            f"{', '.join(p.id for p in parts[:5])}{'...' if len(parts) > 5 else ''}). "
            "Answer 'done' when finished"
        )
        if not ok:
            for p in parts:
                if p.state.value in ("pending", "failed"):
                    s.store.record_outcome(p.id, "needs_human", reason="waiting for the operator",
                                           plan_id=s.plan_id, run_id=s.run_id, actor="executor")  # fmt: skip
            rep.status = "partial"
            rep.handed_to_operator.extend(p.id for p in parts)
            return
        for p in parts:
            s.store.override(p.id, "removed", operator=s.operator.name,
                             reason=f"step {st.id} done by the operator (confirmed)",
                             plan_id=s.plan_id, run_id=s.run_id)  # fmt: skip
            rep.removed_by_operator.append(p.id)
