"""`CellRecords`: the typed, read-only view of one plan's records, for the agent and the console.

    records = CellRecords.open("out/demo/rapid.sqlite")        # its own read-only connection
    records.plan().steps[2].hazards                          # ("high_voltage", "sharp_edges")
    records.parts(step="s02", state="pending")[0].position_battery_m
    records.events(since_seq=120, limit=50)

Everything it returns is a small frozen dataclass (or a plain count table), never a store row or a
table: what sits above the skills (agent, console) reads the records only through this, or through
`CellSession`, which delegates its read methods here. It writes nothing.

Frames and units: part positions in `battery` [m]; times are Unix time [s].
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rapid.errors import StoreError, ValidationError
from rapid.plan.models import PartState
from rapid.skills.safety import Confirmation, SafetyDecision, SafetyPolicy
from rapid.store.records import Event, StoredPart
from rapid.store.store import Store

__all__ = [
    "CellRecords",
    "DetectionView",
    "EventView",
    "OUTCOME_EVENTS",
    "PartView",
    "PlanView",
    "RunView",
    "StepView",
    "removed_part_ids",
]

OUTCOME_EVENTS = ("part.removed", "part.outcome")
"""The event kinds that record a removal's verdict."""

_STATES = tuple(s.value for s in PartState)


@dataclass(frozen=True)
class StepView:
    """One step of the plan: who does it, its hazards, the steps it requires, its part ids."""

    id: str
    name: str
    description: str
    actor: str
    hazards: tuple[str, ...]
    requires: tuple[str, ...]
    part_ids: tuple[str, ...]
    manual_time_s: float | None = None

    @property
    def needs_confirmation(self) -> bool:
        return bool(self.hazards)

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "name": self.name,
            "description": self.description,
            "actor": self.actor,
            "hazards": list(self.hazards),
            "requires": list(self.requires),
            "part_ids": list(self.part_ids),
        }


@dataclass(frozen=True)
class PlanView:
    id: str
    name: str
    battery_model: str
    steps: tuple[StepView, ...]


@dataclass(frozen=True)
class PartView:
    """A part as the records hold it now (no ground truth): position in `battery` [m] or None."""

    id: str
    step_id: str
    label: str
    kind: str
    state: str
    attempts: int
    source: str
    confidence: float
    position_battery_m: tuple[float, float, float] | None

    @property
    def registered(self) -> bool:
        return self.position_battery_m is not None

    @property
    def is_removed(self) -> bool:
        return self.state == PartState.REMOVED.value

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "step_id": self.step_id,
            "label": self.label,
            "kind": self.kind,
            "state": self.state,
            "is_removed": self.is_removed,
            "attempts": self.attempts,
            "source": self.source,
            "confidence": self.confidence,
            "position_battery_m": self.position_battery_m,
        }


@dataclass(frozen=True)
class EventView:
    """One entry of the append-only log."""

    seq: int
    ts: float
    kind: str
    run_id: int | None
    part_id: str | None
    actor: str
    data: dict[str, Any] = field(default_factory=dict)
    plan_id: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "ts": self.ts,
            "kind": self.kind,
            "plan_id": self.plan_id,
            "run_id": self.run_id,
            "part_id": self.part_id,
            "actor": self.actor,
            "data": self.data,
        }


@dataclass(frozen=True)
class RunView:
    id: int
    status: str
    started_at: float
    ended_at: float | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "status": self.status,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
        }


@dataclass(frozen=True)
class DetectionView:
    """A stored detection: label, score, centroid in `frame` [m], the part it was matched to."""

    id: int
    label: str
    score: float
    frame: str
    centroid_m: tuple[float, float, float]
    part_id: str | None
    rejected: bool = False
    extent_m: tuple[float, float, float] | None = None
    run_id: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "label": self.label,
            "score": self.score,
            "frame": self.frame,
            "centroid_m": list(self.centroid_m),
            "part_id": self.part_id,
            "rejected": self.rejected,
            "extent_m": None if self.extent_m is None else list(self.extent_m),
            "run_id": self.run_id,
        }


def part_view(sp: StoredPart) -> PartView:
    pose = sp.pose
    pos = None if pose is None else (pose.position.x, pose.position.y, pose.position.z)
    p = sp.part
    return PartView(
        p.id,
        sp.step_id,
        p.label,
        p.kind.value,
        p.state.value,
        sp.attempts,
        p.source.value,
        p.confidence,
        pos,
    )


def _event(e: Event) -> EventView:
    return EventView(e.seq, e.ts, e.kind, e.run_id, e.part_id, e.actor, dict(e.data), e.plan_id)


class CellRecords:
    """The read-only view of plan `plan_id` (None: the store's only plan) of `store`."""

    def __init__(self, store: Store, plan_id: str | None = None, *, owns_store: bool = False):
        self._store = store
        self._owns_store = owns_store
        ids = store.plan_ids()
        if plan_id is None:
            if len(ids) != 1:
                raise StoreError(
                    f"{store.path}: one plan is needed, the store holds {ids}; name one"
                )
            plan_id = ids[0]
        elif plan_id not in ids:
            raise StoreError(f"{store.path}: no plan {plan_id!r} (plans: {ids})")
        self.plan_id = plan_id
        self._plan: PlanView | None = None
        self._policy = SafetyPolicy(None, store, plan_id)

    @classmethod
    def open(cls, path: str | Path, plan_id: str | None = None) -> CellRecords:
        """A view with its own read-only connection to the store at `path` (close it)."""
        store = Store.open(path, readonly=True)
        try:
            return cls(store, plan_id, owns_store=True)
        except BaseException:
            store.close()
            raise

    def close(self) -> None:
        if self._owns_store:
            self._store.close()

    def __enter__(self) -> CellRecords:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- plan ---------------------------------------------------------------------------------
    def plan(self) -> PlanView:
        """The plan's identity and steps (read once: steps do not change while it runs)."""
        if self._plan is None:
            plan = self._store.export_plan(self.plan_id)
            steps = tuple(
                StepView(
                    s.id,
                    s.name,
                    s.description,
                    s.actor.value,
                    tuple(h.value for h in s.hazards),
                    tuple(s.requires),
                    tuple(p.id for p in s.parts),
                    s.manual_time_s,
                )
                for s in plan.steps
            )
            self._plan = PlanView(plan.id, plan.name, plan.battery_model, steps)
        return self._plan

    def step(self, step_id: str) -> StepView:
        for s in self.plan().steps:
            if s.id == step_id:
                return s
        raise ValidationError(
            f"no step {step_id!r} in the plan; steps are {[s.id for s in self.plan().steps]}",
            path="step_id",
        )

    def step_counts(self) -> dict[str, dict[str, int]]:
        """{step id: {state: number of parts}} in plan order (a step without parts: {})."""
        return self._store.counts(self.plan_id)

    def confirmation(self, step_id: str) -> Confirmation | None:
        """The operator confirmation in force for a hazardous step (`rapid.skills.safety`)."""
        return self._policy.confirmation(step_id)

    def step_decision(self, step_id: str) -> SafetyDecision:
        """Whether the robot may act on the step's parts now (actor, hazards, confirmation)."""
        return self._policy.decide_step(step_id)

    # ---- parts --------------------------------------------------------------------------------
    def parts(
        self,
        step: str | None = None,
        label: str | None = None,
        state: str | Iterable[str] | None = None,
    ) -> list[PartView]:
        """Parts in plan order, filtered by step id, label (case-insensitive) and state(s)."""
        return [
            part_view(p)
            for p in self._store.parts(self.plan_id, step=step, label=label, state=state)
        ]

    def part(self, part_id: str) -> PartView:
        """One part (`StoreError` naming it when the plan holds no such part)."""
        return part_view(self._store.part(part_id, self.plan_id))

    def part_history(self, part_id: str) -> list[EventView]:
        """The events of one part, oldest first."""
        self.part(part_id)
        return [_event(e) for e in self._store.events(plan_id=self.plan_id, part_id=part_id)]

    # ---- events -------------------------------------------------------------------------------
    def events(
        self, since_seq: int = 0, limit: int | None = None, kind: str | None = None
    ) -> list[EventView]:
        """Events after `since_seq`, oldest first (`kind` ending in `.`: a prefix)."""
        return [_event(e) for e in self._store.events(since_seq=since_seq, limit=limit, kind=kind)]

    def recent_events(self, limit: int) -> list[EventView]:
        """The latest `limit` events, oldest first."""
        return self.events(since_seq=max(0, self.last_event_seq() - limit), limit=limit)

    def last_event_seq(self) -> int:
        return self._store.last_event_seq()

    def outcomes(self, limit: int) -> list[EventView]:
        """The latest `limit` removal verdicts of the plan (`part.removed`, `part.outcome`)."""
        rows = [
            _event(e)
            for e in self._store.events(plan_id=self.plan_id, kind="part.")
            if e.kind in OUTCOME_EVENTS
        ]
        return rows[-limit:]

    # ---- detections, runs ---------------------------------------------------------------------
    def detections(self, limit: int, *, include_rejected: bool = False) -> list[DetectionView]:
        """The latest `limit` stored detections of the plan (the rejected ones too when
        `include_rejected`)."""
        rows = self._store.detections(plan_id=self.plan_id, include_rejected=include_rejected)
        return [
            DetectionView(
                d.id,
                d.label,
                d.record.score,
                d.record.frame,
                tuple(float(v) for v in d.record.centroid.array()),
                d.record.part_id,
                d.rejected,
                None
                if d.record.extent_m is None
                else tuple(float(v) for v in d.record.extent_m.array()),
                d.run_id,
            )
            for d in rows[-limit:]
        ]

    def runs(self) -> list[RunView]:
        """The plan's runs, oldest first."""
        return [
            RunView(r.id, r.status.value, r.started_at, r.ended_at)
            for r in self._store.runs(self.plan_id)
        ]

    def run_summaries(self) -> list[dict[str, Any]]:
        """Every run of the plan, oldest first: status, times, simulated cell time [s], removals
        by the robot and by an operator, attempts (`Store.run_summaries`), as plain dicts."""
        return [
            {
                "id": r.run_id,
                "status": r.status.value,
                "started_at": r.started_at,
                "ended_at": r.ended_at,
                "meta": dict(r.meta),
                "sim_time_s": r.sim_time_s,
                "removed_by_robot": r.removed_by_robot,
                "removed_by_operator": r.removed_by_operator,
                "attempts": r.attempts,
            }
            for r in self._store.run_summaries(self.plan_id)
        ]

    def latest_run(self) -> RunView | None:
        runs = self.runs()
        return runs[-1] if runs else None

    def summary(self) -> dict[str, Any]:
        """Record counts (plans, parts, runs, detections, events) and the store's mode."""
        return self._store.summary()

    @staticmethod
    def states() -> tuple[str, ...]:
        return _STATES


def removed_part_ids(path: str | Path) -> list[str]:
    """The ids of the parts recorded removed in the store at `path` (its only plan; none when the
    store holds no plan yet), read through a read-only connection."""
    store = Store.open(path, readonly=True)
    try:
        if not store.plan_ids():
            return []
        with CellRecords(store) as records:
            return [p.id for p in records.parts(state="removed")]
    finally:
        store.close()
