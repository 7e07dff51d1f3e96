"""`StepReview`: the operator reviews a robot step's plan before the robot starts it.

    review = StepReview(session.store, session.plan_id, control=session.control)
    Executor(session, review=review).run()      # each robot step waits after its scan
    # meanwhile, from the console (another thread):
    review.pending()                            # the step waiting, its parts and detections
    review.reject_detection(17, operator="A. Jensen", reason="a reflection, no screw there")
    review.add_fastener("s01", (0.41, -0.22), operator="A. Jensen", reason="missed by the scan")
    review.approve("s01", operator="A. Jensen")

What the operator does is recorded in the store as their own actions, with their name and a
reason, never as a removal (DESIGN.md, principle 3): a rejected detection is flagged rejected
(`detection.rejected`) and the part it was matched to is set aside (`part.override` to `skipped`,
so the robot does not attempt it); an added fastener is a new pending part of the step
(`part.added`, its position in `battery` [m], source `manual`); the approval is a `step.approved`
event naming the operator and the parts approved (`step.review_declined` when declined). The
robot step starts only after the approval; a stop of the run, a decline or the timeout ends the
wait with nothing started.

Thread-safe: the executor's thread waits, the console's threads act; the store serialises writes.
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rapid import bounds
from rapid.cell.spec import CellSpec
from rapid.errors import ValidationError
from rapid.plan.models import FASTENER_KINDS, PartKind, PartSource, PartState
from rapid.skills.control import RunControl
from rapid.store.store import Store

__all__ = [
    "APPROVED_EVENT",
    "REVIEW_DECLINED_EVENT",
    "REVIEW_OPENED_EVENT",
    "PendingReview",
    "StepReview",
]

REVIEW_OPENED_EVENT = "step.review_opened"
APPROVED_EVENT = "step.approved"
REVIEW_DECLINED_EVENT = "step.review_declined"
MAX_REASON_CHARS = 500
_ADDED_ID = re.compile(r"^(?P<step>.+)\.added(?P<n>\d+)$")


@dataclass
class PendingReview:
    """A robot step waiting for the operator: its id, the part ids the executor would remove,
    when it was opened (Unix time [s]), and the run."""

    step_id: str
    part_ids: list[str]
    opened_at: float
    run_id: int | None
    decision: str | None = None  # approved | declined
    operator: str | None = None
    _done: threading.Event = field(default_factory=threading.Event, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            "step_id": self.step_id,
            "part_ids": list(self.part_ids),
            "opened_at": self.opened_at,
            "run_id": self.run_id,
        }


class StepReview:
    """The review gate of plan `plan_id` in `store` (see the module docstring).

    spec: the cell, whose workspace envelope an added fastener must lie in (None: not checked
    here; the safety policy still refuses it before an attempt); control: a stop of the run ends a
    wait (declined); timeout_s: how long a step waits for the operator (None: until approved,
    declined or stopped).
    """

    def __init__(
        self,
        store: Store,
        plan_id: str,
        *,
        spec: CellSpec | None = None,
        control: RunControl | None = None,
        timeout_s: float | None = None,
    ) -> None:
        self.store = store
        self.spec = spec
        self.plan_id = plan_id
        self.control = control
        self.timeout_s = timeout_s
        self._lock = threading.Lock()
        self._pending: PendingReview | None = None

    # ---- the executor's side -------------------------------------------------------------------
    def wait_for_approval(
        self, step_id: str, part_ids: list[str], *, run_id: int | None = None
    ) -> list[str] | None:
        """Open the review of `step_id` (the robot would remove `part_ids`) and wait. Returns the
        part ids to remove once approved: those given, less the ones the operator set aside, plus
        the fasteners added to the step meanwhile; None when declined, stopped or timed out."""
        review = PendingReview(step_id, list(part_ids), time.time(), run_id)
        with self._lock:
            if self.control is not None and self.control.stopped:
                return None
            self._pending = review
        self.store.append_event(
            REVIEW_OPENED_EVENT,
            {"step": step_id, "parts": list(part_ids)},
            plan_id=self.plan_id,
            run_id=run_id,
            actor="executor",
        )
        deadline = None if self.timeout_s is None else time.monotonic() + self.timeout_s
        while not review._done.wait(0.05):
            stopped = self.control is not None and self.control.stopped
            if stopped or (deadline is not None and time.monotonic() > deadline):
                break
        with self._lock:  # decided under the lock: an approval either counts or is refused
            self._pending = None
            if review.decision != "approved":
                review._done.set()
                return None
        return self._approved_parts(review)

    def _approved_parts(self, review: PendingReview) -> list[str]:
        parts = {p.id: p for p in self.store.parts(self.plan_id, step=review.step_id)}
        keep = [
            pid
            for pid in review.part_ids
            if pid in parts and parts[pid].state not in (PartState.SKIPPED, PartState.REMOVED)
        ]
        added = [
            pid
            for pid, p in parts.items()
            if pid not in review.part_ids
            and p.part.is_fastener
            and p.state == PartState.PENDING
            and p.part.source == PartSource.MANUAL
        ]
        return keep + added

    # ---- the console's side --------------------------------------------------------------------
    def pending(self) -> PendingReview | None:
        """The step waiting for the operator (None: none)."""
        with self._lock:
            return self._pending

    def _require_open(self, step_id: str) -> PendingReview:
        review = self._pending
        if review is None or review.step_id != step_id or review._done.is_set():
            raise ValidationError(
                f"step {step_id!r} is not waiting for review"
                + ("" if review is None else f" (step {review.step_id} is)"),
                path="step_id",
            )
        return review

    def approve(self, step_id: str, operator: str) -> PendingReview:
        """The operator approves the robot's plan for `step_id` (waiting for review)."""
        name = _name(operator)
        with self._lock:
            review = self._require_open(step_id)
            parts = self._approved_parts(review)
            self.store.append_event(
                APPROVED_EVENT,
                {"step": step_id, "operator": name, "parts": parts},
                plan_id=self.plan_id,
                run_id=review.run_id,
                actor=name,
            )
            review.decision, review.operator = "approved", name
            review._done.set()
        return review

    def decline(self, step_id: str, operator: str, reason: str) -> PendingReview:
        """The operator declines the step: the robot does not start it (the run stops there)."""
        name, why = _name(operator), _reason(reason)
        with self._lock:
            review = self._require_open(step_id)
            self.store.append_event(
                REVIEW_DECLINED_EVENT,
                {"step": step_id, "operator": name, "reason": why},
                plan_id=self.plan_id,
                run_id=review.run_id,
                actor=name,
            )
            review.decision, review.operator = "declined", name
            review._done.set()
        return review

    def reject_detection(self, detection_id: int, operator: str, reason: str) -> dict[str, Any]:
        """Flag detection `detection_id` a false one; the pending part it was matched to is set
        aside (`skipped`), so the robot does not attempt it. Only while a step is waiting for
        review, and only a detection of one of its parts or unmatched."""
        name, why = _name(operator), _reason(reason)
        det_id = bounds.integer(detection_id, "detection_id", lo=1)
        with self._lock:
            review = self._pending
            if review is None or review._done.is_set():
                raise ValidationError("no step is waiting for review", path="step_id")
            found = [
                d
                for d in self.store.detections(plan_id=self.plan_id, include_rejected=True)
                if d.id == det_id
            ]
            if not found:
                raise ValidationError(f"no detection {det_id} of this plan", path="detection_id")
            det = found[0]
            if det.rejected:
                raise ValidationError(
                    f"detection {det_id} is rejected already", path="detection_id"
                )
            part_id = det.record.part_id
            part = None
            if part_id is not None:
                part = self.store.part(part_id, self.plan_id)
                if part.step_id != review.step_id:
                    raise ValidationError(
                        f"detection {det_id} is of part {part_id} (step {part.step_id}), not of "
                        f"step {review.step_id} under review",
                        path="detection_id",
                    )
            self.store.reject_detection(det_id, f"{why} (operator {name})", actor=name)
            skipped = None
            if part is not None and part.state in (PartState.PENDING, PartState.FAILED):
                self.store.override(
                    part.id,
                    PartState.SKIPPED,
                    operator=name,
                    reason=f"its detection {det_id} rejected as false: {why}",
                    plan_id=self.plan_id,
                    run_id=review.run_id,
                )
                skipped = part.id
        return {"detection_id": det_id, "part_id": part_id, "skipped": skipped}

    def add_fastener(
        self,
        step_id: str,
        position_battery_m: tuple[float, ...] | list[float],
        *,
        operator: str,
        reason: str,
        label: str = "screw",
        kind: str = PartKind.SCREW.value,
    ) -> str:
        """Add a fastener the plan and the scan missed to `step_id` (waiting for review), at
        `position_battery_m` (x, y[, z] in `battery` [m]; z defaults to the step's fasteners'
        height); returns its new part id. The robot attempts it once the step is approved."""
        name, why = _name(operator), _reason(reason)
        label = bounds.text(label, "label", max_chars=200)
        kind_v = bounds.one_of(kind, "kind", [k.value for k in FASTENER_KINDS])
        if not isinstance(position_battery_m, list | tuple) or len(position_battery_m) not in (
            2,
            3,
        ):
            raise ValidationError("position must be [x, y] or [x, y, z] in metres", path="position")
        xyz = [
            bounds.number(v, f"position[{i}]", lo=-5.0, hi=5.0, unit="m")
            for i, v in enumerate(position_battery_m)
        ]
        with self._lock:
            review = self._require_open(step_id)
            siblings = self.store.parts(self.plan_id, step=step_id)
            posed = [p for p in siblings if p.part.is_fastener and p.pose is not None]
            if len(xyz) == 2:
                if not posed:
                    raise ValidationError(
                        f"step {step_id} has no posed fastener to take the height from: give z",
                        path="position",
                    )
                xyz.append(posed[0].pose.position.z)
            if self.spec is not None:
                p_world = (self.spec.T_world_battery() @ np.array([*xyz, 1.0]))[:3]
                why_not = self.spec.workspace.violation(p_world)
                if why_not is not None:
                    raise ValidationError(
                        f"a fastener at {[round(v, 3) for v in xyz]} m (battery) is out of the "
                        f"robot's reach: {why_not}",
                        path="position",
                    )
            orientation = (
                posed[0].pose.orientation.model_dump()
                if posed
                else {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
            )
            n = 1 + max([int(m["n"]) for p in siblings if (m := _ADDED_ID.match(p.id))] or [0])
            part_id = f"{step_id}.added{n:02d}"
            self.store.add_part(
                step_id,
                {
                    "id": part_id,
                    "label": label,
                    "kind": kind_v,
                    "pose": {
                        "position": {"x": xyz[0], "y": xyz[1], "z": xyz[2]},
                        "orientation": orientation,
                    },
                    "source": PartSource.MANUAL.value,
                    "confidence": 1.0,
                    "notes": f"added by {name}: {why}",
                },
                reason=f"{why} (operator {name})",
                plan_id=self.plan_id,
                run_id=review.run_id,
                actor=name,
            )
        return part_id


def _name(operator: Any) -> str:
    return bounds.text(operator, "operator", max_chars=bounds.MAX_NAME_CHARS)


def _reason(reason: Any) -> str:
    return bounds.text(reason, "reason", max_chars=MAX_REASON_CHARS)
