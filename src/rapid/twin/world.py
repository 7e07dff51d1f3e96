"""The twin's world: one battery instance with its ground truth, generated from a plan, seeded.

What the robot is told (the plan) is nominal; what the world holds is the truth of this one pack:

- the pack sits where the spec says plus a **registration offset** (a small planar shift and yaw);
- every part sits at its nominal pose plus a **placement error** (mm in position, a fraction of a
  degree in tilt), has a **state** (`fastened`, `loose`, `removed`, `missing`, `seized`) and an
  **appearance** (`rapid.twin.appearance`);
- the **cover** is in place or lifted off; the **tool** has an extension and may hold a fastener;
- the **arm** is this cell's, not the spec's drawing (`rapid.twin.kinematic_error.ArmTruth`: DH
  deltas, joint zero offsets, the rail's bow, drawn from `WorldConfig.arm_error`), and the camera
  sits on it where the hand-eye error puts it: the twin's devices place the tool and the camera
  where the TRUE kinematics put them, while the robot's code computes with the spec's.

Ground truth is only reachable through `World.ground_truth()`, which returns an immutable snapshot
(`GroundTruth`). Tests, the renderer, the device simulators and benchmarks may read it; the robot's
code (perception, skills, agent) must not — it sees the world only through devices (camera frames,
encoder readings, motor current). A test keeps that rule (`ground_truth` is not referenced outside
`rapid.twin`).

Devices act on the world through a small set of verbs (`set_q`, `fastener_at`, `turn_fastener`,
`take_part`, `remove_cover`); each change bumps `version` so a scene knows when to re-sync.
Everything is thread-safe (simulators run servers in threads).

Frames: `world`, `battery` (`rapid.cell.spec`); a part's frame is documented in
`rapid.twin.appearance` (origin at the centre of the top face, z out of the surface). Units: SI.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from types import MappingProxyType

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rapid.cell.spec import CellSpec
from rapid.errors import StateTransitionError, ValidationError
from rapid.geometry import invert, rot_x, rot_y, rot_z, translation
from rapid.twin.appearance import (
    Appearance,
    ThreadSpec,
    appearance_for,
    class_label_of,
    scaled,
    thread_for,
)
from rapid.twin.cover import CoverGeometry, cover_geometry
from rapid.twin.kinematic_error import ArmErrorConfig, ArmTruth

__all__ = [
    "PartState",
    "NominalPart",
    "WorldConfig",
    "PartTruth",
    "CoverTruth",
    "ToolTruth",
    "GroundTruth",
    "World",
]


class PartState(StrEnum):
    """The physical state of a part in this pack (not the store's bookkeeping state).

    fastened: in place, torqued. loose: backed out some turns (or fully: `free`), still there.
    removed: taken off the pack. missing: never there on this pack (the plan lists it). seized:
    in place and will not turn (corroded, cross-threaded): the nut-runner stalls on it.
    """

    FASTENED = "fastened"
    LOOSE = "loose"
    REMOVED = "removed"
    MISSING = "missing"
    SEIZED = "seized"


SINK_TOLERANCE_M = 0.006
"""A part whose plan pose sinks it deeper than this into the cover is lifted onto it [m]."""

HEAD_CLEARANCE_M = 0.0005
"""A part on the cover whose top would stand less than this above the surface (its head buried
in the sheet, e.g. a screw at a raised panel's edge: invisible and out of the socket's reach) is
lifted onto it as well [m]."""

PRESENT_STATES = frozenset({PartState.FASTENED, PartState.LOOSE, PartState.SEIZED})


@dataclass(frozen=True)
class NominalPart:
    """What the plan says about one part: id, text label, nominal `T_battery_part` (4x4, `battery`
    frame) and its step. `under_cover`: the part is inside the pack, hidden until the cover is off
    (None: decided from the cover's geometry). `look`: the appearance to draw
    (`rapid.twin.appearance.APPEARANCE_LABELS`; None: the label). `thread`: overrides the look's
    thread (e.g. from the plan's fastener details). `size_m`: footprint for sized looks (modules).
    `scale`: the look drawn this much larger (a fastener of another thread size than the look's)."""

    part_id: str
    label: str
    T_battery_part: np.ndarray
    step_id: str | None = None
    under_cover: bool | None = None
    look: str | None = None
    thread: ThreadSpec | None = None
    size_m: tuple[float, float] | None = None
    scale: float = 1.0

    @property
    def look_name(self) -> str:
        return self.look or " ".join(self.label.replace("_", " ").lower().split())


class WorldConfig(BaseModel):
    """How one pack instance deviates from the plan. Lengths in m, angles in rad.

    Sigmas are of normal distributions, clipped at 3 sigma. Fractions draw that share of the
    fasteners into a state; `states` sets named parts explicitly (it wins over the fractions).
    `hand_eye_sigma_*`: error of the true camera mount against the spec's (0: the spec is exact).
    `arm_error`: spread of the arm's absolute positioning error (DH deltas, joint zero offsets,
    the rail's bow; `rapid.twin.kinematic_error`); None: the arm is exactly the spec's.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    registration_sigma_m: float = Field(0.004, ge=0, le=0.05)
    registration_yaw_sigma_rad: float = Field(0.003, ge=0, le=0.05)
    placement_sigma_m: float = Field(0.0012, ge=0, le=0.01)
    placement_z_sigma_m: float = Field(0.0004, ge=0, le=0.01)
    placement_tilt_sigma_rad: float = Field(0.008, ge=0, le=0.1)
    seized_fraction: float = Field(0.0, ge=0, le=1)
    missing_fraction: float = Field(0.0, ge=0, le=1)
    loose_fraction: float = Field(0.0, ge=0, le=1)
    states: dict[str, PartState] = Field(default_factory=dict)
    hand_eye_sigma_m: float = Field(0.0, ge=0, le=0.02)
    hand_eye_sigma_rad: float = Field(0.0, ge=0, le=0.05)
    arm_error: ArmErrorConfig | None = None
    cover_on: bool = True

    @classmethod
    def exact(cls, **overrides) -> WorldConfig:
        """No registration offset, no placement error: the world equals the plan."""
        base = dict(
            registration_sigma_m=0.0,
            registration_yaw_sigma_rad=0.0,
            placement_sigma_m=0.0,
            placement_z_sigma_m=0.0,
            placement_tilt_sigma_rad=0.0,
        )
        base.update(overrides)
        return cls(**base)


@dataclass(frozen=True)
class PartTruth:
    """The truth of one part (a snapshot).

    label: the plan's text; look: what the twin draws; class_label: the detector class it is
    (`rapid.twin.appearance.CLASS_LABELS`; None: no detector class).
    T_world_part: where it is now (a loose fastener has risen by turns x pitch along its z);
    T_world_seat: where it was seated; T_battery_nominal: the plan's pose; thread: None for parts
    that are not screwed; turns_out: turns backed out from seated [rev]; breakaway_torque_nm: the
    torque needed to start it turning (`inf` when seized); under_cover: inside the pack.
    """

    part_id: str
    label: str
    look: str
    class_label: str | None
    state: PartState
    T_world_part: np.ndarray
    T_world_seat: np.ndarray
    T_battery_nominal: np.ndarray
    appearance: Appearance
    thread: ThreadSpec | None
    turns_out: float
    breakaway_torque_nm: float
    under_cover: bool
    step_id: str | None = None

    @property
    def p_world(self) -> np.ndarray:
        """Position of the part frame's origin in `world` [m]."""
        return self.T_world_part[:3, 3].copy()

    @property
    def present(self) -> bool:
        """Physically on the pack (fastened, loose or seized)."""
        return self.state in PRESENT_STATES

    @property
    def is_fastener(self) -> bool:
        return self.thread is not None

    @property
    def free(self) -> bool:
        """A fastener backed out of its whole thread: it can be lifted off."""
        return self.thread is not None and self.turns_out >= self.thread.turns_to_free - 1e-9


@dataclass(frozen=True)
class CoverTruth:
    """The top cover: in place or lifted off, its geometry (`battery` frame) and true pose."""

    in_place: bool
    geometry: CoverGeometry
    T_world_cover: np.ndarray


@dataclass(frozen=True)
class ToolTruth:
    """The nut-runner: its extension and the fastener held in its socket (None: empty)."""

    extension: str
    held_part: str | None = None


@dataclass(frozen=True)
class GroundTruth:
    """An immutable snapshot of the world's truth. NOT for the robot's code (see module doc)."""

    version: int
    seed: int
    T_world_battery: np.ndarray
    T_battery_registration: np.ndarray
    parts: Mapping[str, PartTruth]
    cover: CoverTruth
    tool: ToolTruth
    T_tool0_camera: np.ndarray
    q: np.ndarray
    arm: ArmTruth | None = None

    def T_world_tcp(self) -> np.ndarray:
        """Where the socket tip TRULY is at this joint state (the true kinematics)."""
        return self.arm.tcp(self.q)

    def T_world_camera(self) -> np.ndarray:
        """Where the camera's optical frame TRULY is (true kinematics and true mount)."""
        return self.arm.tool0(self.q) @ self.T_tool0_camera

    def present_parts(self) -> list[PartTruth]:
        return [p for p in self.parts.values() if p.present]


def _rng(seed: int, *key: str) -> np.random.Generator:
    """A stream per (seed, key): adding a part to a plan does not reshuffle the others."""
    words = [int(seed) & 0xFFFFFFFF] + [zlib.crc32(k.encode()) for k in key]
    return np.random.default_rng(words)


def _clipped_normal(rng: np.random.Generator, sigma: float, size=None) -> np.ndarray | float:
    if sigma <= 0:
        return np.zeros(size) if size is not None else 0.0
    return np.clip(rng.normal(0.0, sigma, size), -3 * sigma, 3 * sigma)


class World:
    """Ground truth of one battery instance in the cell, and the verbs devices act on it with.

    Args:
        spec: the cell.
        parts: the nominal parts (`NominalPart`; `World.from_plan` builds them from a `Plan`).
        seed: seeds every random draw (registration, placement, states, appearance).
        config: how this instance deviates from nominal.
        q: initial joint state (default `spec.q_home()`).
        pack: the pack description (`rapid.plan.pack.PackDescription`): outline, cover profile,
            material; None: the cell's outline with the Ioniq 5's cover.
    """

    def __init__(
        self,
        spec: CellSpec,
        parts: Sequence[NominalPart],
        *,
        seed: int = 0,
        config: WorldConfig | None = None,
        q: np.ndarray | None = None,
        pack=None,
    ) -> None:
        self.spec = spec
        self.pack = pack
        self.seed = int(seed)
        self.config = config or WorldConfig()
        self._lock = threading.RLock()
        self._version = 0
        self._check_parts(parts)
        unknown = sorted(set(self.config.states) - {p.part_id for p in parts})
        if unknown:
            raise ValidationError(f"unknown part ids {unknown}", path="config.states")
        self._cover_geometry = cover_geometry(
            spec, [(p.look_name, p.T_battery_part) for p in parts], pack
        )
        self._cover_on = bool(self.config.cover_on)
        self._tool = ToolTruth(extension=spec.tool.extension)
        self._q = np.asarray(spec.q_home() if q is None else q, dtype=float).copy()
        if self._q.shape != (7,):
            raise ValidationError(f"needs shape (7,), got {self._q.shape}", path="q")

        rng = _rng(self.seed, "registration")
        c = self.config
        dx, dy = _clipped_normal(rng, c.registration_sigma_m, 2)
        yaw = float(_clipped_normal(rng, c.registration_yaw_sigma_rad))
        self._T_battery_registration = translation(dx, dy, 0.0) @ rot_z(yaw)
        self._T_world_battery = spec.T_world_battery() @ self._T_battery_registration

        rng = _rng(self.seed, "hand_eye")
        e = _clipped_normal(rng, c.hand_eye_sigma_m, 3)
        r = _clipped_normal(rng, c.hand_eye_sigma_rad, 3)
        self._T_tool0_camera = (
            spec.T_tool0_camera()
            @ translation(*e)
            @ rot_z(float(r[2]))
            @ rot_y(float(r[1]))
            @ rot_x(float(r[0]))
        )

        self._arm = ArmTruth.draw(spec, c.arm_error, _rng(self.seed, "arm"))

        self._parts: dict[str, PartTruth] = {}
        for part in parts:
            self._parts[part.part_id] = self._make_part(part)
        self._cover_parts = [pid for pid, p in self._parts.items() if p.look == "top cover"]
        self._draw_states()
        if not self._cover_on:
            for pid in self._cover_parts:
                self._parts[pid] = replace(self._parts[pid], state=PartState.REMOVED)

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_plan(
        cls,
        spec: CellSpec,
        plan,
        *,
        seed: int = 0,
        config: WorldConfig | None = None,
        q: np.ndarray | None = None,
    ) -> World:
        """The world of one pack described by `plan` (a `rapid.plan.Plan`; its `pack` description
        shapes the cover); see `nominal_parts`."""
        from rapid.twin.plan_parts import nominal_parts

        pack = getattr(plan, "pack", None)
        parts = nominal_parts(spec, plan, seed=seed)
        return cls(spec, parts, seed=seed, config=config, q=q, pack=pack)

    @staticmethod
    def _check_parts(parts: Sequence[NominalPart]) -> None:
        seen: set[str] = set()
        for i, p in enumerate(parts):
            if p.part_id in seen:
                raise ValidationError(
                    f"duplicate part id {p.part_id!r}", path=f"parts[{i}].part_id"
                )
            seen.add(p.part_id)
            T = np.asarray(p.T_battery_part, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValidationError(
                    "needs a finite 4x4 transform", path=f"parts[{i}].T_battery_part"
                )

    def _make_part(self, part: NominalPart) -> PartTruth:
        c = self.config
        rng = _rng(self.seed, "part", part.part_id)
        dx, dy = _clipped_normal(rng, c.placement_sigma_m, 2)
        dz = float(_clipped_normal(rng, c.placement_z_sigma_m))
        tx, ty = _clipped_normal(rng, c.placement_tilt_sigma_rad, 2)
        T_nominal = np.asarray(part.T_battery_part, dtype=float).copy()
        # position error in the battery frame (the surface), tilt about the part's own axes
        T_err_pos = translation(dx, dy, dz)
        T_battery_seat = T_err_pos @ T_nominal @ rot_x(float(tx)) @ rot_y(float(ty))
        look = part.look_name
        thread = part.thread if part.thread is not None else thread_for(look)
        breakaway = math.inf
        if thread is not None:
            breakaway = thread.tightening_torque_nm * float(rng.uniform(0.8, 1.2))
        under = part.under_cover
        if under is None:
            under = self._cover_geometry.is_under(T_nominal[:3, 3])
        appearance = appearance_for(look, _rng(self.seed, "look", part.part_id), size_m=part.size_m)
        appearance = scaled(appearance, part.scale)
        if not under:
            # a part the plan puts inside the cover's sheet (a pose taken from its hole, say)
            # sits on the sheet: its top one part-height above the surface
            x, y, z_top = T_battery_seat[:3, 3]
            surface = self._cover_geometry.surface_z(float(x), float(y))
            if surface is not None and (
                z_top - appearance.height_m < surface - SINK_TOLERANCE_M
                or z_top < surface + HEAD_CLEARANCE_M
            ):
                T_battery_seat[2, 3] = surface + appearance.height_m
        T_world_seat = self._T_world_battery @ T_battery_seat
        return PartTruth(
            part_id=part.part_id,
            label=part.label,
            look=look,
            class_label=class_label_of(look),
            state=PartState.FASTENED,
            T_world_part=T_world_seat,
            T_world_seat=T_world_seat,
            T_battery_nominal=T_nominal,
            appearance=appearance,
            thread=thread,
            turns_out=0.0,
            breakaway_torque_nm=breakaway,
            under_cover=bool(under),
            step_id=part.step_id,
        )

    def _draw_states(self) -> None:
        c = self.config
        rng = _rng(self.seed, "states")
        fasteners = sorted(pid for pid, p in self._parts.items() if p.is_fastener)
        for pid in fasteners:
            u = rng.uniform()
            if u < c.missing_fraction:
                self._set(pid, PartState.MISSING)
            elif u < c.missing_fraction + c.seized_fraction:
                self._set(pid, PartState.SEIZED)
            elif u < c.missing_fraction + c.seized_fraction + c.loose_fraction:
                self._set(pid, PartState.LOOSE, turns_out=float(rng.uniform(0.5, 3.0)))
        for pid, state in c.states.items():
            self._set(pid, PartState(state))

    def _set(self, pid: str, state: PartState, turns_out: float | None = None) -> None:
        p = self._parts[pid]
        if state in (PartState.FASTENED, PartState.SEIZED):
            turns = 0.0
        elif state == PartState.LOOSE:
            turns = p.turns_out if turns_out is None else turns_out
            if p.thread is not None:
                turns = min(max(turns, 0.25), p.thread.turns_to_free)
        else:
            turns = p.turns_out
        breakaway = math.inf if state == PartState.SEIZED else p.breakaway_torque_nm
        if state != PartState.SEIZED and not math.isfinite(breakaway) and p.thread is not None:
            breakaway = p.thread.tightening_torque_nm
        self._parts[pid] = replace(
            p,
            state=state,
            turns_out=turns,
            T_world_part=self._risen(p, turns),
            breakaway_torque_nm=breakaway,
        )

    @staticmethod
    def _risen(p: PartTruth, turns: float) -> np.ndarray:
        if p.thread is None or turns <= 0:
            return p.T_world_seat
        return p.T_world_seat @ translation(0.0, 0.0, turns * p.thread.pitch_m)

    # ---- the one door to the truth --------------------------------------------------------------
    def ground_truth(self) -> GroundTruth:
        """GROUND TRUTH of this pack (immutable snapshot). For tests, the renderer, the device
        simulators and benchmarks — never for the robot's own code."""
        with self._lock:
            return GroundTruth(
                version=self._version,
                seed=self.seed,
                T_world_battery=self._T_world_battery.copy(),
                T_battery_registration=self._T_battery_registration.copy(),
                parts=MappingProxyType(dict(self._parts)),
                cover=CoverTruth(
                    in_place=self._cover_on,
                    geometry=self._cover_geometry,
                    T_world_cover=self._T_world_battery.copy(),
                ),
                tool=self._tool,
                T_tool0_camera=self._T_tool0_camera.copy(),
                q=self._q.copy(),
                arm=self._arm,
            )

    # ---- public, non-truth state ----------------------------------------------------------------
    @property
    def version(self) -> int:
        """Incremented on every change (joint state, part state, cover): scenes re-sync on it."""
        return self._version

    @property
    def cover_geometry(self) -> CoverGeometry:
        """The top cover's shape (raised panel, flange, lip) as the pack description and the
        parts' nominal poses give it: the pack model the collision checks share, not truth."""
        return self._cover_geometry

    @property
    def arm_truth(self) -> ArmTruth:
        """GROUND TRUTH: this cell's true kinematics (the twin's devices place the tool and the
        camera with it; the robot's code never reads it)."""
        return self._arm

    def true_tcp(self, q: np.ndarray | None = None) -> np.ndarray:
        """GROUND TRUTH: the socket tip's true `T_world_tcp` at `q` (default: the joints now)."""
        return self._arm.tcp(self.q if q is None else q)

    @property
    def part_ids(self) -> list[str]:
        """The ids of the plan's parts (what the plan already says; no truth)."""
        return list(self._parts)

    @property
    def q(self) -> np.ndarray:
        """The robot's joint state q = [gantry_m, j1..j6] (what its encoders read) [m, rad]."""
        with self._lock:
            return self._q.copy()

    # ---- verbs the twin's devices act with ------------------------------------------------------
    def set_q(self, q: np.ndarray) -> None:
        """Set the robot's joint state (the twin arm and gantry call this) [m, rad]. Limits are
        the devices' job; this only checks the shape and finiteness."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValidationError(f"needs 7 finite numbers, got {q!r}", path="q")
        with self._lock:
            self._q = q.copy()
            self._version += 1

    def set_gantry(self, position_m: float) -> None:
        """Set joint 0 only (the gantry simulator calls this) [m]."""
        with self._lock:
            q = self._q.copy()
            q[0] = float(position_m)
            self.set_q(q)

    def fastener_at(
        self,
        T_world_tcp: np.ndarray,
        *,
        lateral_tol_m: float = 0.003,
        axial_tol_m: float = 0.004,
        max_tilt_rad: float = math.radians(8.0),
    ) -> str | None:
        """The present fastener the socket at `T_world_tcp` is seated on, or None.

        Seated means: the socket tip within `axial_tol_m` of the fastener's top along its axis,
        within `lateral_tol_m` of its axis (the socket's lead-in chamfer) and the approach (TCP z)
        within `max_tilt_rad` of anti-parallel to the fastener's z. Hidden parts (under the cover
        while it is on) are never reachable.
        """
        T = np.asarray(T_world_tcp, dtype=float)
        p_tip, z_tcp = T[:3, 3], T[:3, 2]
        best, best_d = None, math.inf
        with self._lock:
            for pid, p in self._parts.items():
                if not (p.present and p.is_fastener) or (p.under_cover and self._cover_on):
                    continue
                z_part = p.T_world_part[:3, 2]
                if float(np.dot(-z_tcp, z_part)) < math.cos(max_tilt_rad):
                    continue
                d = p_tip - p.T_world_part[:3, 3]
                axial = float(np.dot(d, z_part))
                lateral = float(np.linalg.norm(d - axial * z_part))
                if abs(axial) <= axial_tol_m and lateral <= lateral_tol_m and lateral < best_d:
                    best, best_d = pid, lateral
        return best

    def turn_fastener(self, part_id: str, angle_rad: float) -> float:
        """Turn a fastener by `angle_rad` (> 0 loosens, < 0 tightens) and return the angle it
        actually turned [rad]: 0 when seized, missing or removed; loosening stops when it is free
        and tightening when it is seated. The first loosening turn makes it `loose`; tightening it
        fully home makes it `fastened` again. (Whether the tool had the torque to break it away is
        the nut-runner simulator's call, from `breakaway_torque_nm`.)"""
        with self._lock:
            p = self._part(part_id)
            if p.thread is None:
                raise ValidationError(f"part {part_id!r} ({p.label}) is not threaded", "part_id")
            if p.state not in (PartState.FASTENED, PartState.LOOSE):
                return 0.0
            turns = p.turns_out + float(angle_rad) / (2 * math.pi)
            turns = min(max(turns, 0.0), p.thread.turns_to_free)
            done = (turns - p.turns_out) * 2 * math.pi
            if done == 0.0:
                return 0.0
            state = PartState.FASTENED if turns <= 0.0 else PartState.LOOSE
            self._parts[part_id] = replace(
                p, state=state, turns_out=turns, T_world_part=self._risen(p, turns)
            )
            self._version += 1
            return done

    def take_part(self, part_id: str, *, into_tool: bool = False) -> None:
        """Take a part off the pack (state `removed`): a free fastener, or a part that is not
        screwed (the top cover's part: `remove_cover()`). `into_tool=True` leaves it in the
        nut-runner's socket (`ToolTruth.held_part`). Raises `StateTransitionError` for a fastener
        still in its thread, or a hidden part."""
        with self._lock:
            if part_id in self._cover_parts:
                self.remove_cover()
                return
            p = self._part(part_id)
            if not p.present:
                raise StateTransitionError(f"part {part_id!r} is {p.state.value}; nothing to take")
            if p.under_cover and self._cover_on:
                raise StateTransitionError(f"part {part_id!r} is under the cover; remove it first")
            if p.is_fastener and not p.free:
                raise StateTransitionError(
                    f"fastener {part_id!r} is {p.state.value} with {p.turns_out:.2f} of "
                    f"{p.thread.turns_to_free:.2f} turns out; back it out first"
                )
            self._parts[part_id] = replace(p, state=PartState.REMOVED)
            if into_tool:
                self._tool = replace(self._tool, held_part=part_id)
            self._version += 1

    def drop_held_part(self) -> str | None:
        """Empty the socket (into the parts bin); returns the part id it held."""
        with self._lock:
            held = self._tool.held_part
            self._tool = replace(self._tool, held_part=None)
            self._version += 1
            return held

    def remove_cover(self, *, force: bool = False) -> None:
        """Lift the top cover off (the plan's manual step). Refused while a fastener on top of the
        cover is still in place, unless `force` (a person prying it off)."""
        with self._lock:
            if not force:
                holding = sorted(
                    pid
                    for pid, p in self._parts.items()
                    if p.is_fastener and p.present and not p.under_cover and not p.free
                )
                if holding:
                    raise StateTransitionError(
                        f"{len(holding)} fasteners still hold the cover (e.g. {holding[:3]}); "
                        "remove them first or pass force=True"
                    )
            self._cover_on = False
            for pid in self._cover_parts:
                self._parts[pid] = replace(self._parts[pid], state=PartState.REMOVED)
            self._version += 1

    def set_part_state(self, part_id: str, state: PartState | str) -> None:
        """Force a part into `state` (fault injection, test set-up)."""
        try:
            state = PartState(state)
        except ValueError:
            raise ValidationError(
                f"unknown state {state!r}; one of {[s.value for s in PartState]}", path="state"
            ) from None
        with self._lock:
            self._part(part_id)
            self._set(part_id, state)
            self._version += 1

    def _part(self, part_id: str) -> PartTruth:
        try:
            return self._parts[part_id]
        except KeyError:
            raise ValidationError(f"no part {part_id!r} in this world", path="part_id") from None

    def __repr__(self) -> str:
        return f"<World seed={self.seed} parts={len(self._parts)} version={self._version}>"


def world_to_battery(truth: GroundTruth, p_world: Iterable[float]) -> np.ndarray:
    """A world point in the TRUE battery frame (tests and benchmarks) [m]."""
    p = np.append(np.asarray(list(p_world), dtype=float), 1.0)
    return (invert(truth.T_world_battery) @ p)[:3]
