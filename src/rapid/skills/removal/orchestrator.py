"""`RemovalSkills`: the removal skills of a session, and their loop over parts.

`remove_many` orders the parts (TSP from the TCP), removes each (`one_part.remove_one`), reports
progress to a callback (`progress.RemovalProgress`) before each part (then the run may pause or
stop) and after its outcome, and for `servo_retry` makes a second pass with the learnt offset; it
tells the attempts which part comes next (`view_ahead`: the post-check looks from that part's
first view, one transfer fewer a fastener). The
object holds what the attempts share: the tunables, the camera (`eye.Eye`), the learnt offset
(`learning.OffsetLearner`) and the servo's reference (`reference.ServoReference`).
"""

from __future__ import annotations

import numpy as np

from rapid.errors import DeviceError, KinematicsError, RapidError, WorkspaceViolation
from rapid.plan.models import FASTENER_KINDS
from rapid.skills.detect import MetalHeadDetector
from rapid.skills.removal.eye import Eye
from rapid.skills.removal.learning import OffsetLearner
from rapid.skills.removal.one_part import initial_target, remove_one
from rapid.skills.removal.params import ApproachParams, RetryPolicy, ServoParams
from rapid.skills.removal.progress import ProgressCallback, ProgressEvent, RemovalProgress
from rapid.skills.removal.reference import (
    ServoReference,
    load_servo_reference,
    save_servo_reference,
)
from rapid.skills.results import RemovalOutcome, Signature, Strategy
from rapid.skills.unscrew import UnscrewParams

__all__ = ["RemovalSkills"]


class RemovalSkills:
    """The removal skills of a `CellSession` (`session.skills()`)."""

    def __init__(self, session, *, retry: RetryPolicy | None = None) -> None:
        self.session = session
        self.spec = session.spec
        self.cell = session.cell
        self.store = session.store
        self.approach = ApproachParams()
        self.unscrew_params = UnscrewParams()
        self.retry = retry or RetryPolicy()
        self.detector = MetalHeadDetector()
        self.eye = Eye(
            self.cell, self.spec, self.detector, ServoParams(), hover_m=self.approach.hover_m
        )
        self.learner = OffsetLearner()
        self.adaptive = False
        """`servo_retry` is running: learn and apply the systematic offset."""
        self.servoing = False
        self.servo_reference: ServoReference | None = self._stored_servo_reference()
        """Recorded once per plan on the first seated socket of a servo strategy (and saved)."""
        self.T_world_battery = self.spec.T_world_battery()
        self._next: tuple[str, Strategy] | None = None
        """The part `remove_many` takes up next, and its strategy (`view_ahead`)."""

    @property
    def servo_params(self) -> ServoParams:
        return self.eye.params

    @servo_params.setter
    def servo_params(self, params: ServoParams) -> None:
        self.eye.params = params

    def checkpoint(self) -> None:
        """The run control's pause / stop point."""
        self.session.control.checkpoint()

    # ---- many ---------------------------------------------------------------------------------
    def remove_many(
        self,
        part_ids: list[str],
        strategy: Strategy,
        *,
        order: bool = True,
        on_progress: ProgressCallback | None = None,
    ) -> list[RemovalOutcome]:
        """Remove the parts (TSP order when `order`), then `servo_retry`'s second pass;
        `on_progress` hears of each part before it starts (then the run may pause or stop) and
        when its outcome is in."""
        ids = list(dict.fromkeys(part_ids))
        if order and len(ids) > 1:
            ids = self.tsp_order(ids)
        notify = on_progress or (lambda _p: None)
        notify(RemovalProgress(ProgressEvent.ORDERED, len(ids)))
        out: list[RemovalOutcome] = []
        try:
            for k, pid in enumerate(ids):
                removed = sum(o.removed for o in out)
                notify(RemovalProgress(ProgressEvent.STARTING, len(ids), len(out), removed, pid))
                self.checkpoint()
                self._next = (ids[k + 1], strategy) if k + 1 < len(ids) else None
                o = self.remove_one(pid, strategy)
                out.append(o)
                removed += o.removed
                notify(RemovalProgress(ProgressEvent.DONE, len(ids), len(out), removed, pid, o))
        finally:
            self._next = None
        return self.second_pass(out, strategy, on_progress=on_progress)

    def second_pass(
        self,
        outcomes: list[RemovalOutcome],
        strategy: Strategy,
        *,
        on_progress: ProgressCallback | None = None,
    ) -> list[RemovalOutcome]:
        """`servo_retry`: try once more the fasteners that found nothing to engage before the
        cell's systematic offset was learnt (they were handed over; the store allows the retry)."""
        if strategy != Strategy.SERVO_RETRY or not self.learner.learnt:
            return outcomes
        out = list(outcomes)
        again_ids = [
            i
            for i, o in enumerate(out)
            if o.handed_to_operator and o.signature in (Signature.NO_ENGAGEMENT, Signature.CAM_OUT)
        ]
        for n, i in enumerate(again_ids):
            o = out[i]
            if on_progress is not None:
                on_progress(
                    RemovalProgress(
                        ProgressEvent.STARTING,
                        len(again_ids),
                        n,
                        part_id=o.part_id,
                        second_pass=True,
                    )
                )
            self.checkpoint()
            nxt = again_ids[n + 1] if n + 1 < len(again_ids) else None
            self._next = None if nxt is None else (out[nxt].part_id, strategy)
            try:
                again = self.remove_one(o.part_id, strategy)
            finally:
                self._next = None
            out[i] = RemovalOutcome(
                again.part_id,
                again.removed,
                again.state,
                again.strategy,
                again.signature,
                o.attempts + again.attempts,
                again.evidence,
                again.reason,
                again.handed_to_operator,
                o.sim_time_s + again.sim_time_s,
            )
            if on_progress is not None:
                on_progress(
                    RemovalProgress(
                        ProgressEvent.DONE,
                        len(again_ids),
                        n + 1,
                        part_id=o.part_id,
                        outcome=out[i],
                        second_pass=True,
                    )
                )
        return out

    def tsp_order(self, ids: list[str]) -> list[str]:
        """Visit order of `ids` (LKH over their positions from the robot's TCP)."""
        from rapid.sequencing.order import order_tasks

        pts, have, rest = [], [], []
        for pid in ids:
            p = self.estimate(pid)
            if p is None:
                rest.append(pid)
            else:
                pts.append(p)
                have.append(pid)
        if len(have) < 2:
            return have + rest
        depot = self.cell.arm.T_world_tcp()[:3, 3]
        res = order_tasks(np.array(pts), depot, spec=self.spec)
        return [have[i] for i in res.order] + rest

    @property
    def looks_ahead(self) -> bool:
        """A next part to look from after this one, with a full camera to look with."""
        return self._next is not None and self.cell.camera is not None

    def view_ahead(self) -> np.ndarray | None:
        """The configuration of the next part's first view (the camera over its first estimate),
        prepared in the eye so that the part's first view is this one; None without a next part
        (a single removal, the last of a run), or when it is removed already or has no view."""
        if self._next is None:
            return None
        part_id, strategy = self._next
        if self.store.part(part_id, self.session.plan_id).state.value == "removed":
            return None
        target = initial_target(self, part_id, strategy)
        if target.p_world is None:
            return None
        try:
            return self.eye.prepare_view(target.p_world)
        except (KinematicsError, WorkspaceViolation):
            return None

    def estimate(self, part_id: str) -> np.ndarray | None:
        """The part's position in `world` from the store (None without a pose) [m]."""
        sp = self.store.part(part_id, self.session.plan_id)
        if sp.pose is None:
            return None
        return (self.T_world_battery @ sp.pose.matrix())[:3, 3]

    def other_head_nearer(
        self, part_id: str, p_found: np.ndarray, p_own: np.ndarray
    ) -> tuple[str, float] | None:
        """Another fastener of the plan whose estimate lies nearer `p_found` (a servo's
        converged head) than `p_own` (the target's estimate) does, across the cover (x, y), with
        that distance [m]; None when the target's own is the nearest. A servo that ends there
        locked onto the neighbour's head, not its own."""
        d_own = float(np.hypot(*(np.asarray(p_found) - p_own)[:2]))
        best: tuple[str, float] | None = None
        for sp in self.store.parts(self.session.plan_id, registered=True):
            if sp.part.id == part_id or sp.part.kind not in FASTENER_KINDS:
                continue
            p = (self.T_world_battery @ sp.pose.matrix())[:3, 3]
            d = float(np.hypot(*(np.asarray(p_found) - p)[:2]))
            if d < d_own and (best is None or d < best[1]):
                best = (sp.part.id, d)
        return best

    # ---- one ----------------------------------------------------------------------------------
    def remove_one(self, part_id: str, strategy: Strategy | str) -> RemovalOutcome:
        """Remove one part with `strategy`; the store records every try and the verdict
        (`one_part.remove_one`); the wall time the cell spent planning for it is kept in
        `cell.motion_stats.by_part`."""
        self.cell.cover_in_place = self.cover_in_place()
        n0 = len(self.cell.motion_stats.plan_s)
        try:
            return remove_one(self, part_id, strategy)
        finally:
            stats = self.cell.motion_stats
            stats.by_part[part_id] = stats.by_part.get(part_id, 0.0) + sum(stats.plan_s[n0:])
            stats.by_part_cpu[part_id] = stats.by_part_cpu.get(part_id, 0.0) + sum(
                stats.plan_cpu_s[n0:]
            )

    def cover_in_place(self) -> bool:
        """The top cover is on the pack: no cover part of the plan is recorded removed (the
        collision model's cover is then an obstacle)."""
        removed = self.store.parts(self.session.plan_id, kind="cover", state="removed")
        return not removed

    # ---- the servo's reference ----------------------------------------------------------------
    def wants_reference(self) -> bool:
        """A servo strategy without a reference yet, on a cell with a camera: record one on the
        next seated socket."""
        return (
            self.servoing
            and self.servo_params.use_reference
            and self.servo_reference is None
            and self.eye.available
        )

    def check_reference_capability(self) -> None:
        """Refuse (`DeviceError` naming it) a servo reference on an arm without lateral compliance."""
        if self.wants_reference() and not self.cell.arm.supports_lateral_compliance:
            raise DeviceError(
                f"the servo reference needs the arm capability 'lateral_compliance', which "
                f"{type(self.cell.arm).__name__} does not declare; give the skills "
                "ServoParams(use_reference=False) to servo on the nominal hand-eye transform"
            )

    def keep_servo_reference(self, ref: ServoReference) -> None:
        """Use `ref` from now on and save it with the plan."""
        self.servo_reference = ref
        save_servo_reference(
            self.store, ref, plan_id=self.session._pid(), run_id=self.session.run_id
        )

    def _stored_servo_reference(self) -> ServoReference | None:
        try:
            plan_id = self.session._pid()
        except RapidError:
            return None
        return load_servo_reference(self.store, plan_id)
