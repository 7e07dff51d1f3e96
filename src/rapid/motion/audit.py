"""The collision audit: what the arm executed, checked in the cell's collision model.

Two pieces, usable on any cell (twin or real):

- `AuditingArm(inner)`: an `Arm` that delegates to `inner` and records every motion it executes,
  as `ExecutedMotion`s (joint-space vertices plus how the path between them runs).
- `audit_trajectories(spec, motions, margin_m=...) -> AuditReport`: resamples each motion so that
  no robot point moves more than `resolution_m` (5 mm) between consecutive samples (the collision
  model's sweep bounds, `CollisionModel.sweep_bound` with the lever arms at each segment start),
  checks every sample in `CollisionModel` and counts motions and samples in collision (signed
  distance < 0) or inside the margin, by geom pair, with the penetration depths.

What the wrapper sees, through the `Arm` interface only:

| call | recorded path | exact? |
| --- | --- | --- |
| `execute_trajectory(traj)` | `traj.q`, every sample | yes: the samples commanded and accepted |
| `move_to_joints(q)` | joints before -> after, straight in joint space | yes for the twin's trapezoid and a UR `movej` (both interpolate joints linearly); the timing is not seen |
| `move_linear(T)` | the TCP's straight line before -> after, rebuilt with the closed-form IK seeded along it (the arm's own method: the twin's `linear_path`, a UR `movel`) | the path, not the driver's own samples (the interface returns none) |
| `start_force_mode` | joints before -> after: the descent onto the contact, a line along the TCP's +z | endpoints measured, the line between them rebuilt |
| force mode until `stop_force_mode` | joints when force mode settled -> joints at the stop (the socket riding up with the fastener, the lateral compliance) | endpoints only: the follower moves the arm in the background and the interface has no stream of its samples |
| any other method of the inner arm (e.g. the twin's `comply_laterally`) | joints before -> after when they changed | endpoints only |

A motion that raises part way is recorded as far as the arm went (a trajectory: its samples up
to the one nearest where the arm stopped), never as its full command. With a twin at `time_scale = 0` every motion is
instantaneous, so polling `joint_positions()` from a thread would see nothing between the calls;
the table above is what can be measured.

Allowed contacts: the socket (`tool_socket`) touching the fastener it is seated on, during the
force-mode descent, while in force mode and on the lift-off from it (the linear move that
follows a hold starts on the seat), and nothing else. The seated fastener is the part
primitive nearest the socket tip at the end of the descent (within `SEAT_RADIUS_M`); with parts not
modelled as obstacles the socket has nothing it may touch, and every contact counts. In force
mode, the socket within the margin of the cover without touching it is allowed as well (counted
in `allowed_near_cover`): on its seated fastener down to `SEATED_SHEET_TOLERANCE_M` inside the
modelled sheet (a socket resting on a 4 mm head lies less than the 5 mm margin above the sheet
the fastener goes through, touching only the head; the model's flange is flat at the median
seat height, the twin's seats vary by a few mm), with no fastener under it at `SEATED_COVER_CLEARANCE_M` or more (a socket that
landed on the sheet itself, a miss, is nearer than that, and counts).

The approach (the linear move straight before a force-mode descent) may end inside the margin of
the fastener that descent seats on, never touching it (counted in `allowed_approach`): it stops
the skills' 1 cm above the *estimated* head, and an estimate a few millimetres low puts that
point within 5 mm of the real head, which the descent then meets at the force mode's speed. Any
other pair, and any penetration of that fastener, counts.

Units: m, rad. `q = [gantry_m, j1..j6]`.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from rapid.cell.mjcf import CoverShape, PartGeom
from rapid.cell.spec import CellSpec
from rapid.devices.interfaces import Arm, JointTrajectory
from rapid.devices.wrapping import WrappedArmState
from rapid.kinematics.fk import fk_tcp
from rapid.motion.collision import CollisionModel

__all__ = [
    "AUDIT_RESOLUTION_M",
    "SEAT_RADIUS_M",
    "SEATED_COVER_CLEARANCE_M",
    "AuditReport",
    "AuditingArm",
    "ExecutedMotion",
    "MotionKind",
    "PairStats",
    "audit_figures",
    "audit_trajectories",
]

AUDIT_RESOLUTION_M = 0.005
"""Largest robot-point displacement between consecutive audited samples [m]."""

SEATED_COVER_CLEARANCE_M = 0.0015
"""In force mode, the socket this far or farther from the cover is resting on a head, not on the
sheet (the lowest heads stand 4 mm; the arm's nominal-to-true error is about 1 mm) [m]."""

SEATED_SHEET_TOLERANCE_M = 0.0015
"""On its seated fastener the socket may appear this far inside the modelled sheet [m]: the
pack model's flange is flat at the median seat height while the twin's seats vary by a few mm,
and the arm's nominal-to-true error is about 1 mm; the twin's contact holds it on the head."""

SEAT_RADIUS_M = 0.02
"""A part primitive this close to the socket tip at the end of a descent is the seated fastener
[m] (the socket's radius plus the twin's placement error)."""

_LINEAR_STEP_M = 0.002
_LINEAR_STEP_RAD = 0.01


class MotionKind(StrEnum):
    """How the arm moved between a motion's recorded vertices."""

    TRAJECTORY = "trajectory"  # execute_trajectory: the commanded samples
    JOINT = "joint"  # move_to_joints: straight in joint space
    LINEAR = "linear"  # move_linear: straight TCP line, gantry fixed
    FORCE_DESCENT = "force_descent"  # start_force_mode: along the TCP's +z onto the contact
    FORCE_HOLD = "force_hold"  # while in force mode: riding up, lateral compliance
    OTHER = "other"  # another method of the inner arm that moved it


FORCE_KINDS = frozenset({MotionKind.FORCE_DESCENT, MotionKind.FORCE_HOLD})


@dataclass(frozen=True)
class ExecutedMotion:
    """One executed motion: `q (N, 7)` vertices [m, rad], N >= 1, and how the path runs between
    them (`kind`); `call` names the arm method; `failed` when the call raised part way."""

    kind: MotionKind
    q: np.ndarray
    call: str
    failed: bool = False

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float).reshape(-1, 7)
        if len(q) < 1 or not np.all(np.isfinite(q)):
            raise ValueError(f"{self.call}: q needs >= 1 finite row of 7 joints")
        object.__setattr__(self, "q", q)


class AuditingArm(WrappedArmState, Arm):
    """An `Arm` that records what `inner` executes (see the module docstring).

    Attribute reads that the `Arm` interface does not define (a twin's `motion_time_s`,
    `comply_laterally`, ...) go to `inner`, so the skills see the same arm; those that are methods
    are wrapped so that a motion they make is recorded (kind `OTHER`, or `FORCE_HOLD` in force
    mode). `motions` is the record, in execution order.
    """

    name = "audited arm"

    def __init__(self, inner: Arm) -> None:
        if not isinstance(inner, Arm):
            raise TypeError(f"AuditingArm wraps an Arm, got {type(inner).__name__}")
        super().__init__(inner.spec)
        self.inner = inner
        self.motions: list[ExecutedMotion] = []
        self._force_q: np.ndarray | None = None  # joints when force mode settled

    def comply_laterally(self) -> float:
        # in force mode: part of the hold, recorded when force mode ends
        return self.inner.comply_laterally()

    # ---- lifecycle: the inner arm's ---------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def connect(self) -> AuditingArm:
        self.inner.connect()
        return self

    def disconnect(self) -> None:
        self._close_force_hold()
        self.inner.disconnect()

    def stop(self) -> None:
        self.inner.stop()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self._close_force_hold()
        finally:
            self.inner.__exit__(exc_type, exc, tb)

    def _connect(self) -> None:
        self.inner.connect()

    def _disconnect(self) -> None:
        self.inner.disconnect()

    def _stop(self) -> None:
        self.inner.stop()

    # ---- state -------------------------------------------------------------------------------
    def _joint_positions(self) -> np.ndarray:
        return self.inner.joint_positions()

    def joint_positions(self) -> np.ndarray:
        return self.inner.joint_positions()

    def T_world_tcp(self) -> np.ndarray:
        return self.inner.T_world_tcp()

    # ---- motions -----------------------------------------------------------------------------
    def _recorded(self, kind: MotionKind, call: str, run: Callable[[], Any], path=None) -> Any:
        """Run `run`, then record the motion: `path(q_before, q_after)` gives the vertices
        (default: before -> after). Nothing is recorded when the joints did not change."""
        q0 = self.inner.joint_positions()
        try:
            out = run()
        except BaseException:
            q1 = self.inner.joint_positions()
            if _moved(q0, q1):
                done = path(q0, q1) if path is not None else np.stack([q0, q1])
                self.motions.append(ExecutedMotion(kind, done, call, failed=True))
            raise
        q1 = self.inner.joint_positions()
        vertices = path(q0, q1) if path is not None else np.stack([q0, q1])
        if _moved(vertices.min(axis=0), vertices.max(axis=0)):
            self.motions.append(ExecutedMotion(kind, vertices, call))
        return out

    def execute_trajectory(self, trajectory: JointTrajectory) -> None:
        self._close_force_hold()
        self._recorded(
            MotionKind.TRAJECTORY,
            "execute_trajectory",
            lambda: self.inner.execute_trajectory(trajectory),
            path=lambda q0, q1: _executed_part(trajectory.q, q1),
        )

    def move_to_joints(self, q: np.ndarray, speed_scale: float = 1.0) -> None:
        self._close_force_hold()
        self._recorded(
            MotionKind.JOINT, "move_to_joints", lambda: self.inner.move_to_joints(q, speed_scale)
        )

    def move_linear(self, T_world_tcp: np.ndarray, speed_m_s: float = 0.05) -> None:
        self._close_force_hold()
        self._recorded(
            MotionKind.LINEAR,
            "move_linear",
            lambda: self.inner.move_linear(T_world_tcp, speed_m_s),
        )

    def start_force_mode(self, force_n: float) -> None:
        self._close_force_hold()
        self._recorded(
            MotionKind.FORCE_DESCENT,
            "start_force_mode",
            lambda: self.inner.start_force_mode(force_n),
        )
        self._force_q = self.inner.joint_positions()

    def stop_force_mode(self) -> None:
        try:
            self.inner.stop_force_mode()
        finally:
            self._close_force_hold()

    def _close_force_hold(self) -> None:
        """Record the force-mode hold (joints when it settled -> now), once."""
        if self._force_q is None:
            return
        q0, self._force_q = self._force_q, None
        if not self.inner.is_connected:
            return
        q1 = self.inner.joint_positions()
        if _moved(q0, q1):
            self.motions.append(
                ExecutedMotion(MotionKind.FORCE_HOLD, np.stack([q0, q1]), "force mode")
            )

    # hooks the public methods above bypass (kept for the abstract interface)
    def _move_to_joints(self, q: np.ndarray, speed_scale: float) -> None:
        self.move_to_joints(q, speed_scale)

    def _execute_trajectory(self, trajectory: JointTrajectory) -> None:
        self.execute_trajectory(trajectory)

    # ---- the inner arm's own capabilities ----------------------------------------------------
    def __getattr__(self, name: str) -> Any:
        # only called for attributes this class lacks: the inner arm's extras (twin capabilities)
        if name.startswith("__") or name in _OWN:
            raise AttributeError(name)
        value = getattr(self.inner, name)
        if not inspect.ismethod(value) or name.startswith("_"):
            return value  # data and wiring (e.g. `seated_part`) as they are

        def recorded(*args, **kwargs):
            if self._force_q is not None:
                # in force mode: part of the hold, recorded when force mode ends
                return value(*args, **kwargs)
            return self._recorded(MotionKind.OTHER, name, lambda: value(*args, **kwargs))

        return recorded

    def __setattr__(self, name: str, value: Any) -> None:
        # once wrapped, new attributes (the builder's wiring, e.g. `seated_part`) go to the inner
        # arm, which reads them; this class's own attributes stay here
        own = name in self.__dict__ or hasattr(type(self), name) or "inner" not in self.__dict__
        if own or name in _OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)


_OWN = frozenset({"inner", "motions", "_force_q", "spec", "_connected"})


def _executed_part(q: np.ndarray, q_end: np.ndarray) -> np.ndarray:
    """The samples of a trajectory `q (N, 7)` up to the one nearest where the arm is now
    (`q_end`), ending there: all of it after a complete execution, the part run when stopped."""
    if not _moved(q[-1], q_end):
        return q
    k = int(np.argmin(np.max(np.abs(q - q_end), axis=1)))
    return np.vstack([q[: k + 1], q_end])


def _moved(q0: np.ndarray, q1: np.ndarray) -> bool:
    return bool(np.max(np.abs(np.asarray(q1) - np.asarray(q0))) > 1e-9)


# ---------------------------------------------------------------------------------------------
# The audit
# ---------------------------------------------------------------------------------------------
@dataclass
class PairStats:
    """One geom pair's offending samples: how many, in how many motions, and the signed
    distances [m] (negative: penetration)."""

    samples: int = 0
    motions: int = 0
    distances_m: list[float] = field(default_factory=list, repr=False)

    @property
    def worst_m(self) -> float:
        return min(self.distances_m) if self.distances_m else math.nan

    @property
    def median_m(self) -> float:
        return float(np.median(self.distances_m)) if self.distances_m else math.nan


@dataclass
class AuditReport:
    """The audit of a list of executed motions (see `audit_trajectories`).

        motions / samples: audited; flagged_motions / flagged_samples: holding at least one
        non-allowed pair closer than the margin; colliding_samples: of those, penetrating (signed
        distance < 0); allowed_samples: samples whose only contacts are the socket on its seated
        fastener during force mode, or in force mode near the cover without touching it (of those,
    allowed_near_cover: with the socket near the cover); allowed_approach: approach samples whose only
        pair is the socket within the margin of (not touching) the fastener the next descent seats
        on; by_pair: per geom pair (sorted names); penetrations_m: per
        colliding sample its deepest penetration (> 0) [m]; by_kind: flagged motions per
        `MotionKind`; rebuilt_failures: linear paths the IK could not rebuild (checked as
        joint-space lines instead); check_s: wall time of the checks [s].
    """

    margin_m: float
    resolution_m: float
    cover: bool
    parts_collide: bool
    motions: int = 0
    samples: int = 0
    flagged_motions: int = 0
    flagged_samples: int = 0
    colliding_samples: int = 0
    allowed_samples: int = 0
    allowed_near_cover: int = 0
    allowed_approach: int = 0
    by_pair: dict[tuple[str, str], PairStats] = field(default_factory=dict)
    penetrations_m: list[float] = field(default_factory=list, repr=False)
    by_kind: dict[str, list[int]] = field(default_factory=dict)
    rebuilt_failures: int = 0
    check_s: float = 0.0
    flagged_indices: list[int] = field(default_factory=list, repr=False)
    """Positions of the flagged motions in the audited list."""

    @property
    def penetration_median_m(self) -> float:
        return float(np.median(self.penetrations_m)) if self.penetrations_m else 0.0

    @property
    def penetration_worst_m(self) -> float:
        return max(self.penetrations_m) if self.penetrations_m else 0.0

    @property
    def collisions(self) -> int:
        """The benchmark column: samples in collision or inside the margin (allowed excluded)."""
        return self.flagged_samples

    def as_json(self) -> dict[str, Any]:
        pairs = sorted(self.by_pair.items(), key=lambda kv: -kv[1].samples)
        return {
            "margin_m": self.margin_m,
            "resolution_m": self.resolution_m,
            "cover": self.cover,
            "parts_collide": self.parts_collide,
            "motions": self.motions,
            "samples": self.samples,
            "flagged_motions": self.flagged_motions,
            "flagged_samples": self.flagged_samples,
            "colliding_samples": self.colliding_samples,
            "allowed_samples": self.allowed_samples,
            "allowed_near_cover": self.allowed_near_cover,
            "allowed_approach": self.allowed_approach,
            "penetration_median_m": self.penetration_median_m,
            "penetration_worst_m": self.penetration_worst_m,
            "by_kind": {k: {"motions": v[0], "flagged": v[1]} for k, v in self.by_kind.items()},
            "by_pair": [
                {
                    "pair": list(k),
                    "samples": s.samples,
                    "motions": s.motions,
                    "median_distance_m": s.median_m,
                    "worst_distance_m": s.worst_m,
                }
                for k, s in pairs
            ],
            "rebuilt_failures": self.rebuilt_failures,
            "check_s": self.check_s,
        }

    def lines(self, top: int = 12) -> list[str]:
        """A short human-readable summary."""
        out = [
            f"{self.flagged_motions} of {self.motions} executed motions hold configurations in "
            f"collision or within {1000 * self.margin_m:g} mm; {self.flagged_samples} of "
            f"{self.samples} samples ({self.colliding_samples} penetrating), at most "
            f"{1000 * self.resolution_m:g} mm apart; cover {'on' if self.cover else 'off'}, parts "
            f"{'obstacles' if self.parts_collide else 'not obstacles'}",
            f"penetration median {1000 * self.penetration_median_m:.1f} mm, worst "
            f"{1000 * self.penetration_worst_m:.1f} mm; allowed (socket on its seated fastener "
            f"in force mode): {self.allowed_samples} samples, {self.allowed_near_cover} of them with the "
            f"socket resting >= {1000 * SEATED_COVER_CLEARANCE_M:g} mm above the cover; "
            f"{self.allowed_approach} approach samples within the margin of (not touching) the "
            "fastener the descent then seats on",
            "by motion kind (flagged / executed): "
            + ", ".join(f"{k} {v[1]}/{v[0]}" for k, v in sorted(self.by_kind.items())),
        ]
        for (g1, g2), s in sorted(self.by_pair.items(), key=lambda kv: -kv[1].samples)[:top]:
            out.append(
                f"  {g1} - {g2}: {s.samples} samples in {s.motions} motions, distance median "
                f"{1000 * s.median_m:.1f} mm, worst {1000 * s.worst_m:.1f} mm"
            )
        return out


def audit_trajectories(
    spec: CellSpec,
    motions: Iterable[ExecutedMotion | JointTrajectory | np.ndarray],
    *,
    margin_m: float = 0.0,
    cover: bool | CoverShape = True,
    parts: Sequence[PartGeom] | None = None,
    parts_collide: bool = True,
    resolution_m: float = AUDIT_RESOLUTION_M,
    allowed: bool = True,
    model: CollisionModel | None = None,
) -> AuditReport:
    """Check executed motions in the cell's collision model (see the module docstring).

    Args:
        spec: the cell.
        motions: `ExecutedMotion`s (from `AuditingArm.motions`), or joint trajectories / `(N, 7)`
            arrays (straight in joint space between samples).
        margin_m: a pair closer than this counts [m] (0: penetration only).
        cover: whether the pack's top cover is an obstacle (a `CoverShape`: its panel and flange).
        parts: plan parts as primitives (None: none); `parts_collide`: whether they are obstacles.
        resolution_m: largest robot-point displacement between samples [m].
        allowed: whether the socket's contact with its seated fastener in force mode is allowed.
        model: a prepared `CollisionModel` (its own cover, parts and margin are then used).
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be finite and > 0, got {resolution_m}")
    if model is None:
        model = CollisionModel(
            spec,
            parts,
            cover=cover,
            margin_m=margin_m,
            resolution_m=resolution_m,
            parts_collide=parts_collide,
        )
    report = AuditReport(
        margin_m=model.margin_m,
        resolution_m=resolution_m,
        cover=bool(cover),
        parts_collide=parts_collide,
    )
    part_pos = {f"part/{p.name}": np.asarray(p.p_world, dtype=float) for p in parts or ()}
    rebuild = _LinearRebuilder(spec)
    t0 = time.perf_counter()
    seated: str | None = None
    previous: MotionKind | None = None
    executed = [_as_motion(item) for item in motions]
    for index, motion in enumerate(executed):
        path = _path(motion, rebuild, report)
        samples = _resample(model, path, resolution_m)
        # the lift-off (the linear move that ends a force-mode hold) leaves the same seat
        lift_off = motion.kind == MotionKind.LINEAR and previous in FORCE_KINDS
        force = motion.kind in FORCE_KINDS or lift_off
        if motion.kind == MotionKind.FORCE_DESCENT:
            seated = _seated_part(spec, motion.q[-1], part_pos) if allowed else None
        elif not force:
            seated = None
        # the approach that ends where the next descent starts, onto the fastener it seats on
        approached = None
        following = executed[index + 1] if index + 1 < len(executed) else None
        if (
            allowed
            and motion.kind == MotionKind.LINEAR
            and not lift_off
            and following is not None
            and following.kind == MotionKind.FORCE_DESCENT
        ):
            approached = _seated_part(spec, following.q[-1], part_pos)
        previous = motion.kind
        kind = report.by_kind.setdefault(str(motion.kind), [0, 0])
        kind[0] += 1
        report.motions += 1
        report.samples += len(samples)
        flagged = False
        pairs_here: set[tuple[str, str]] = set()
        free = model.free_batch(samples)  # the cheap pass; pairs only where something is near
        for q in samples[~free]:
            contacts = model.contacts(q)
            if not contacts:
                continue
            counted = [
                c
                for c in contacts
                if not (force and seated is not None and _is_seat(c.geom1, c.geom2, seated))
                and not (force and _resting_over_cover(c, seated))
                and not (
                    approached is not None
                    and c.distance_m >= 0
                    and _is_seat(c.geom1, c.geom2, approached)
                )
            ]
            if not counted:
                if approached is not None:
                    report.allowed_approach += 1
                    continue
                report.allowed_samples += 1
                report.allowed_near_cover += any(_resting_over_cover(c, seated) for c in contacts)
                continue
            flagged = True
            report.flagged_samples += 1
            deepest = min(c.distance_m for c in counted)
            if deepest < 0:
                report.colliding_samples += 1
                report.penetrations_m.append(-deepest)
            worst_per_pair: dict[tuple[str, str], float] = {}
            for c in counted:
                key = tuple(sorted((c.geom1, c.geom2)))
                worst_per_pair[key] = min(worst_per_pair.get(key, math.inf), c.distance_m)
            for key, d in worst_per_pair.items():
                stats = report.by_pair.setdefault(key, PairStats())
                stats.samples += 1
                stats.distances_m.append(d)
                pairs_here.add(key)
        for key in pairs_here:
            report.by_pair[key].motions += 1
        if flagged:
            report.flagged_motions += 1
            report.flagged_indices.append(index)
            kind[1] += 1
    report.check_s = time.perf_counter() - t0
    return report


def audit_figures(
    spec: CellSpec,
    motions: Iterable[ExecutedMotion | JointTrajectory | np.ndarray],
    *,
    cover: bool | CoverShape = True,
    parts: Sequence[PartGeom] | None = None,
) -> dict[str, Any]:
    """The `collisions` columns of a job's report and of a removal bench row: the executed motions
    audited at the spec's margin (`DEFAULT_MARGIN_M`), the cover as given, the parts as obstacles
    at their poses before the run (a removed one stays an obstacle, which only adds counts near
    it), with the audit's own wall time [s]."""
    from rapid.motion.collision import DEFAULT_MARGIN_M

    t0 = time.perf_counter()
    report = audit_trajectories(
        spec, motions, margin_m=DEFAULT_MARGIN_M, cover=cover, parts=parts, parts_collide=True
    )
    return {
        "collisions": report.collisions,
        "collision_motions": report.flagged_motions,
        "audited_motions": report.motions,
        "audited_samples": report.samples,
        "allowed_samples": report.allowed_samples,
        "allowed_near_cover": report.allowed_near_cover,
        "allowed_approach": report.allowed_approach,
        "collision_pairs": {
            f"{a}-{b}": st.samples for (a, b), st in sorted(report.by_pair.items())
        },
        "audit_wall_s": round(time.perf_counter() - t0, 2),
    }


def _as_motion(item: ExecutedMotion | JointTrajectory | np.ndarray) -> ExecutedMotion:
    if isinstance(item, ExecutedMotion):
        return item
    if isinstance(item, JointTrajectory):
        return ExecutedMotion(MotionKind.TRAJECTORY, item.q, "trajectory")
    return ExecutedMotion(MotionKind.TRAJECTORY, np.asarray(item, dtype=float), "array")


def _resting_over_cover(c, seated: str | None) -> bool:
    """The socket near the cover: on its seated fastener down to `SEATED_SHEET_TOLERANCE_M`
    inside the modelled sheet (the head holds it there), at least `SEATED_COVER_CLEARANCE_M`
    away when no fastener is under it (a socket that landed on the sheet is nearer)."""
    other = c.geom2 if c.geom1 == "tool_socket" else c.geom1 if c.geom2 == "tool_socket" else ""
    floor = -SEATED_SHEET_TOLERANCE_M if seated is not None else SEATED_COVER_CLEARANCE_M
    return other.startswith("battery_cover") and c.distance_m >= floor


def _is_seat(g1: str, g2: str, seated: str) -> bool:
    return {g1, g2} == {"tool_socket", seated}


def _seated_part(spec: CellSpec, q: np.ndarray, part_pos: dict[str, np.ndarray]) -> str | None:
    """The part primitive nearest the socket tip at `q`, within `SEAT_RADIUS_M` (the tip is on
    the fastener's head, so the lateral distance is what counts)."""
    if not part_pos:
        return None
    p = fk_tcp(spec, q)[:3, 3]
    best, best_d = None, SEAT_RADIUS_M
    for name, c in part_pos.items():
        d = float(np.hypot(*(p[:2] - c[:2])))
        if d < best_d and -0.01 <= p[2] - c[2] <= 0.05:
            best, best_d = name, d
    return best


def _path(motion: ExecutedMotion, rebuild: _LinearRebuilder, report: AuditReport) -> np.ndarray:
    """The motion's joint-space polyline (vertices close enough that straight joint segments
    between them follow the executed path)."""
    if motion.kind in (MotionKind.LINEAR, MotionKind.FORCE_DESCENT) and len(motion.q) == 2:
        rebuilt = rebuild(motion.q[0], motion.q[1])
        if rebuilt is not None:
            return rebuilt
        report.rebuilt_failures += 1
    return motion.q


def _resample(model: CollisionModel, path: np.ndarray, resolution_m: float) -> np.ndarray:
    """Samples of a joint polyline `(N, 7)` no more than `resolution_m` of robot-point motion
    apart (sweep bounds with the lever arms at each segment's start), vertices included."""
    if len(path) == 1:
        return path.copy()
    dq = np.diff(path, axis=0)
    # the global lever arms bound the local ones: a segment they keep within one step needs no
    # kinematics pass (most of a 10 ms trajectory's segments)
    coarse = np.ceil(np.asarray(model.sweep_bound(dq)) / resolution_m)
    out = [path[:1]]
    for i, step in enumerate(dq):
        if not np.any(step):
            continue
        if coarse[i] <= 1:
            out.append(path[i + 1 : i + 2])
            continue
        local = model.local_lever_arms(path[i])
        n = max(1, math.ceil(float(model.sweep_bound(step, local)) / resolution_m))
        s = np.arange(1, n + 1, dtype=float) / n
        out.append(path[i] + s[:, None] * step)
    return np.concatenate(out)


class _LinearRebuilder:
    """The joint path of a straight TCP line between two configurations (gantry fixed,
    orientation by slerp), by the closed-form IK seeded along the line: what the twin's
    `linear_path` and a UR `movel` execute. None where the IK has no solution on the way."""

    def __init__(self, spec: CellSpec) -> None:
        self.spec = spec
        self._ik = None

    def __call__(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray | None:
        from scipy.spatial.transform import Rotation, Slerp

        if abs(q1[0] - q0[0]) > 1e-6:
            return None  # the gantry moved: not a linear arm move
        T0, T1 = fk_tcp(self.spec, q0), fk_tcp(self.spec, q1)
        dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
        ang = float(Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).magnitude())
        n = max(2, math.ceil(max(dist / _LINEAR_STEP_M, ang / _LINEAR_STEP_RAD)) + 1)
        if n <= 2:
            return np.stack([q0, q1])
        s = np.linspace(0.0, 1.0, n)
        R = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))(s)
        R = R.as_matrix()
        ik = self._solver()
        qs = np.empty((n, 7))
        qs[0] = q0
        for i in range(1, n - 1):
            T = np.eye(4)
            T[:3, :3] = R[i]
            T[:3, 3] = T0[:3, 3] + s[i] * (T1[:3, 3] - T0[:3, 3])
            best = ik.solve(T, qs[i - 1]).best
            if best is None:
                return None
            qs[i] = best
        qs[-1] = q1
        # a branch switch on the way is not a straight line: fall back to the joint line
        if np.max(np.abs(np.diff(qs[:, 1:], axis=0))) > 0.2:
            return None
        return qs

    def _solver(self):
        if self._ik is None:
            from rapid.kinematics.gantry import GantryIK, IKWeights

            self._ik = GantryIK(
                self.spec, weights=IKWeights(proximity=0.0, area=0.0), gantry_offsets_m=(0.0,)
            )
        return self._ik
