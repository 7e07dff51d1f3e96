"""The disassembly plan: ordered steps S, each with its interchangeable tasks T_s (parts).

A `Plan` is the JSON document of the paper's workflow (Fig. 2): steps in the order disassembly must
proceed; inside a step, parts that can be removed in any order (the sequencer picks one). Tasks are
nested in their step, as in the paper.

Frame. Every part pose is expressed in the `battery` frame of the cell (`rapid.cell.spec`): origin
at the centre of the pack's footprint on the table, x along its length, z up, metres. The world pose
of a part is `spec.T_world_battery() @ part.pose.matrix()`. The plan says so in its `frame` field.

A part's own frame: origin at the centre of the fastener head (or the part's grasp/contact point),
z along the fastener's axis pointing out of the surface. The nut-runner approaches against z (the
TCP's approach axis is anti-parallel to the part's z). A pose of `None` means "not known yet, to be
registered by a scan" (the later steps of a template).

State. `state` is the part's place in the store's state machine (pending, attempting, removed,
failed, needs_human, skipped); `is_removed` mirrors the research system's flag and is always
`state == "removed"`. On input either may be given; when both are given they must agree.

Units are SI: metres, newton-metres, seconds.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

from rapid.errors import PlanError
from rapid.geometry import Pose
from rapid.plan.pack import PackDescription

__all__ = [
    "PLAN_FORMAT",
    "Actor",
    "Hazard",
    "PartKind",
    "PartSource",
    "PartState",
    "ThreadSize",
    "Drive",
    "Fastener",
    "Part",
    "Step",
    "Plan",
    "FASTENER_KINDS",
    "NOMINAL_TORQUE_NM",
    "cross_check",
    "check_ids",
]

PLAN_FORMAT = "rapid.plan/1"
"""The value of `Plan.format`; bumped when the JSON layout changes incompatibly."""

Identifier = Annotated[
    str,
    StringConstraints(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:\-]*$"),
]
"""Step and part ids: 1-64 characters, letters, digits and `_ . : -`, not starting with a symbol."""

Text = Annotated[str, StringConstraints(max_length=4000)]
Label = Annotated[str, StringConstraints(min_length=1, max_length=200, strip_whitespace=True)]


class Actor(StrEnum):
    """Who carries out a step."""

    ROBOT = "robot"
    HUMAN = "human"
    BOTH = "both"


class Hazard(StrEnum):
    """Hazards of a step; a step with any hazard needs an operator's confirmation before it starts."""

    HIGH_VOLTAGE = "high_voltage"
    HEAVY_LIFT = "heavy_lift"
    SHARP_EDGES = "sharp_edges"
    PINCH_POINT = "pinch_point"
    CHEMICAL = "chemical"


class PartKind(StrEnum):
    """What a part is. `label` stays free text (open vocabulary); the kind drives the skills."""

    SCREW = "screw"
    NUT = "nut"
    BOLT = "bolt"
    BUSBAR = "busbar"
    CABLE = "cable"
    WIRE_HARNESS = "wire_harness"
    COVER = "cover"
    MODULE = "module"
    CONNECTOR = "connector"
    OTHER = "other"


FASTENER_KINDS = frozenset({PartKind.SCREW, PartKind.NUT, PartKind.BOLT})
"""Kinds that may carry `Fastener` details and that the nut-runner removes."""


class PartSource(StrEnum):
    """Where a part's pose came from."""

    TAUGHT = "taught"  # an operator moved the arm to it
    VISION = "vision"  # a scan detected and lifted it to 3D
    MANUAL = "manual"  # typed in / edited by a person
    TEMPLATE = "template"  # from a plan template (nominal, unverified on this pack)


class PartState(StrEnum):
    """A part's state in the store's state machine (see `rapid.store.states`)."""

    PENDING = "pending"
    ATTEMPTING = "attempting"
    REMOVED = "removed"
    FAILED = "failed"
    NEEDS_HUMAN = "needs_human"
    SKIPPED = "skipped"


class ThreadSize(StrEnum):
    """Metric coarse thread sizes the nut-runner handles."""

    M6 = "M6"
    M8 = "M8"
    M10 = "M10"
    M12 = "M12"
    M14 = "M14"


NOMINAL_TORQUE_NM: dict[ThreadSize, float] = {
    ThreadSize.M6: 10.0,
    ThreadSize.M8: 25.0,
    ThreadSize.M10: 49.0,
    ThreadSize.M12: 85.0,
    ThreadSize.M14: 135.0,
}
"""Typical class 8.8 tightening torques [N m] (orientation only; a plan's own value wins)."""


class Drive(StrEnum):
    """How the tool engages the fastener."""

    HEX = "hex"  # external hex head / nut: a socket
    HEX_SOCKET = "hex_socket"  # internal hex (Allen)
    TORX = "torx"
    PHILLIPS = "phillips"
    SLOTTED = "slotted"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)


class Fastener(_Model):
    """Details of a threaded fastener. Unknown values stay `None`."""

    thread: ThreadSize | None = Field(None, description="metric thread size, M6..M14")
    drive: Drive | None = Field(None, description="how the tool engages it")
    socket_size_m: float | None = Field(
        None, gt=0, le=0.05, allow_inf_nan=False, description="socket / key size across flats [m]"
    )
    thread_length_m: float | None = Field(
        None, gt=0, le=0.5, allow_inf_nan=False, description="engaged thread length [m]"
    )
    torque_nm: float | None = Field(
        None, gt=0, le=500, allow_inf_nan=False, description="tightening torque [N m]"
    )

    def nominal_torque_nm(self) -> float | None:
        """The plan's torque, else the typical torque of its thread size, else None."""
        if self.torque_nm is not None:
            return self.torque_nm
        return NOMINAL_TORQUE_NM.get(self.thread) if self.thread else None


class Part(_Model):
    """One task t_{s,i}: a part to remove. Pose in the `battery` frame (None: not registered yet)."""

    id: Identifier = Field(description="unique within the plan")
    label: Label = Field(description="open-vocabulary text label, e.g. 'screw', 'orange cover'")
    kind: PartKind = PartKind.OTHER
    pose: Pose | None = Field(
        None, description="T_battery_part; null when the part is still to be registered by a scan"
    )
    fastener: Fastener | None = None
    tool: str | None = Field(None, max_length=200, description="tool, when not the step's tool")
    state: PartState = PartState.PENDING
    is_removed: bool = Field(False, description="state == 'removed' (the research system's flag)")
    source: PartSource = PartSource.TEMPLATE
    confidence: float = Field(1.0, ge=0.0, le=1.0, allow_inf_nan=False)
    notes: Text = ""

    @model_validator(mode="before")
    @classmethod
    def _state_from_flag(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        if "is_removed" in data and "state" not in data:
            flag = data["is_removed"]
            if isinstance(flag, bool):
                data = {**data, "state": PartState.REMOVED if flag else PartState.PENDING}
        elif "state" in data and "is_removed" not in data:
            state = data["state"]
            if isinstance(state, str):
                data = {**data, "is_removed": state == PartState.REMOVED.value}
        return data

    @model_validator(mode="after")
    def _check(self) -> Part:
        if self.is_removed != (self.state == PartState.REMOVED):
            raise ValueError(
                f"is_removed = {str(self.is_removed).lower()} contradicts state = "
                f"'{self.state.value}'; give one of them, or make them agree"
            )
        if self.fastener is not None and self.kind not in FASTENER_KINDS:
            raise ValueError(
                f"fastener details given for a part of kind '{self.kind.value}'; "
                f"only {sorted(k.value for k in FASTENER_KINDS)} are fasteners"
            )
        return self

    @property
    def is_fastener(self) -> bool:
        return self.kind in FASTENER_KINDS

    @property
    def registered(self) -> bool:
        """Whether the part has a pose (False: to be registered by a scan)."""
        return self.pose is not None


class Step(_Model):
    """One disassembly step s: who does it, its hazards, and its interchangeable parts T_s."""

    id: Identifier
    name: Label = Field(description="short title")
    description: Text = ""
    actor: Actor = Actor.ROBOT
    hazards: list[Hazard] = Field(
        default_factory=list, description="any hazard requires an operator's confirmation"
    )
    tool: str | None = Field(None, max_length=200)
    requires: list[Identifier] = Field(
        default_factory=list, description="ids of earlier steps that must be finished first"
    )
    expected_count: int | None = Field(
        None, ge=0, le=100_000, description="parts the step holds when complete (manual teardown)"
    )
    manual_time_s: float | None = Field(
        None, ge=0, allow_inf_nan=False, description="time of the manual teardown [s]"
    )
    manual_workers: int | None = Field(None, ge=1, le=100)
    parts: list[Part] = Field(default_factory=list)
    notes: Text = ""

    @model_validator(mode="after")
    def _check(self) -> Step:
        dup = [h.value for h, n in Counter(self.hazards).items() if n > 1]
        if dup:
            raise ValueError(f"hazards listed twice: {dup}")
        return self

    @property
    def needs_confirmation(self) -> bool:
        """True when an operator must confirm before this step starts (it has hazards)."""
        return bool(self.hazards)

    def count(self, state: PartState | None = None) -> int:
        """Number of parts (in `state`, when given)."""
        return sum(1 for p in self.parts if state is None or p.state == state)


class Plan(_Model):
    """A disassembly plan: ordered steps, poses in the `battery` frame, SI units.

    Cross-field rules (checked on construction, reported with their JSON path): step ids and part
    ids are unique across the plan; `requires` names earlier steps only.
    """

    format: Literal["rapid.plan/1"] = PLAN_FORMAT
    id: Identifier
    name: Label
    battery_model: str = Field("hyundai_ioniq5", max_length=200)
    frame: Literal["battery"] = Field(
        "battery", description="frame of every part pose: world = T_world_battery @ pose"
    )
    description: Text = ""
    pack: PackDescription | None = Field(
        None,
        description="the pack model's description (outline, cover profile, fasteners; "
        "docs/packs.md); null: the cell's battery outline and the Ioniq 5's cover",
    )
    steps: list[Step] = Field(min_length=1)

    @model_validator(mode="after")
    def _cross_check(self) -> Plan:
        problems = cross_check(self)
        if problems:
            path, msg = problems[0]
            raise PlanError(msg, path=path, errors=problems)
        return self

    # ---- queries ------------------------------------------------------------------------------
    def iter_parts(self) -> Iterator[tuple[Step, Part]]:
        """(step, part) for every part, in plan order."""
        for step in self.steps:
            for part in step.parts:
                yield step, part

    def parts(self) -> list[Part]:
        return [p for _, p in self.iter_parts()]

    def step(self, step_id: str) -> Step:
        for s in self.steps:
            if s.id == step_id:
                return s
        raise KeyError(f"no step '{step_id}'; steps are {[s.id for s in self.steps]}")

    def part(self, part_id: str) -> Part:
        for _, p in self.iter_parts():
            if p.id == part_id:
                return p
        raise KeyError(f"no part '{part_id}' in plan '{self.id}'")

    def step_of(self, part_id: str) -> Step:
        for s, p in self.iter_parts():
            if p.id == part_id:
                return s
        raise KeyError(f"no part '{part_id}' in plan '{self.id}'")

    def count(self, state: PartState | None = None) -> int:
        return sum(s.count(state) for s in self.steps)

    def to_json(self, indent: int | None = 2) -> str:
        return self.model_dump_json(indent=indent)


def cross_check(plan: Plan) -> list[tuple[str, str]]:
    """Rules across fields, as (JSON path, message) pairs; empty when the plan is consistent."""
    return check_ids([(s.id, list(s.requires), [p.id for p in s.parts]) for s in plan.steps])


def check_ids(
    steps: list[tuple[str | None, list[str | None], list[str | None]] | None],
) -> list[tuple[str, str]]:
    """Unique step and part ids, `requires` naming earlier steps. Each step is given as
    (id, requires, part ids); None stands for a value that is not a string (reported elsewhere)."""
    problems: list[tuple[str, str]] = []
    step_at: dict[str, int] = {}
    for i, step in enumerate(steps):
        if step is None or step[0] is None:
            continue
        if step[0] in step_at:
            problems.append(
                (
                    f"steps[{i}].id",
                    f"duplicate step id '{step[0]}' (first at steps[{step_at[step[0]]}])",
                )
            )
        else:
            step_at[step[0]] = i
    for i, step in enumerate(steps):
        if step is None:
            continue
        for j, ref in enumerate(step[1]):
            if ref is None:
                continue
            path = f"steps[{i}].requires[{j}]"
            if ref not in step_at:
                problems.append((path, f"unknown step '{ref}'; steps are {list(step_at)}"))
            elif step_at[ref] >= i:
                problems.append(
                    (
                        path,
                        f"step '{ref}' is not before step '{step[0]}'; requires names earlier steps",
                    )
                )
    part_at: dict[str, str] = {}
    for i, step in enumerate(steps):
        if step is None:
            continue
        for k, part_id in enumerate(step[2]):
            if part_id is None:
                continue
            path = f"steps[{i}].parts[{k}].id"
            if part_id in part_at:
                problems.append(
                    (path, f"duplicate part id '{part_id}' (first at {part_at[part_id]})")
                )
            else:
                part_at[part_id] = path
    return problems
