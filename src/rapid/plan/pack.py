"""The pack description: what a user writes once per pack model (docs/packs.md).

A `PackDescription` says what the robot and the twin need to know about a pack model: its outline
and size, the top cover's height profile (a perimeter flange, the main panel, raised panels, steps
and recesses), the cover's material and colour, the fastener types (kind, drive, thread, torque)
and where they sit (rim patterns, inner grids, explicit points), the disassembly steps with the
later steps' parts where they are known, and the module grid inside. It belongs to the job, not
to the cell: a plan carries it (`Plan.pack`), `rapid plan new --pack pack.toml` expands it into a
plan (`rapid.plan.templates.packs.plan_from_pack`), and the cell keeps only where the pack lies on
its table (`cell.toml`'s `battery.placement`). `cell_for_pack(spec, pack)` is the cell with this
pack's outline for the code that sizes things from `spec.battery` (scan views, collision box;
`rapid.plan.pack_cell`).

Frame: the cell's `battery` frame (origin at the centre of the pack's footprint on the table, x
along its length, z up). Heights are z in that frame, i.e. above the table's top. Units: SI.

Validation is the plan's (`rapid.plan.io`): strict JSON types, every problem reported with its
JSON path (`pack.fasteners[2].type`), cross-field rules (known type and step names, regions
inside the outline, heights below the outline's top, fasteners apart) checked on construction.
"""

from __future__ import annotations

import math
from collections import Counter
from enum import StrEnum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

from rapid.errors import PlanError

__all__ = [
    "PACK_FORMAT",
    "Outline",
    "Region",
    "PanelKind",
    "CoverPanel",
    "CoverFinish",
    "CoverMaterial",
    "CoverProfile",
    "FastenerType",
    "RimPattern",
    "GridPattern",
    "PointsPattern",
    "FastenerGroup",
    "PartCount",
    "PackStep",
    "Interior",
    "PackDescription",
    "MIN_FASTENER_SPACING_M",
]

PACK_FORMAT = "rapid.pack/1"
"""The value of `PackDescription.format`."""

MIN_FASTENER_SPACING_M = 0.025
"""Two fasteners of a pack closer than this (horizontally) are a mistake in the description [m]:
the nut-runner's socket (about 20 mm across) could not seat on either."""

Identifier = Annotated[
    str,
    StringConstraints(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:\-]*$"),
]
Label = Annotated[str, StringConstraints(min_length=1, max_length=200, strip_whitespace=True)]
Text = Annotated[str, StringConstraints(max_length=4000)]
Length = Annotated[float, Field(gt=0, le=5.0, allow_inf_nan=False)]
Height = Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)]
Coordinate = Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)


class Outline(_Model):
    """The pack's footprint (a rectangle centred on the battery frame's origin) and its height:
    the top of the highest cover surface above the table [m]."""

    length_m: Length = Field(description="along x [m]")
    width_m: Length = Field(description="along y [m]")
    height_m: Height = Field(description="top of the highest cover surface above the table [m]")

    @property
    def size_m(self) -> tuple[float, float, float]:
        return (self.length_m, self.width_m, self.height_m)


class Region(_Model):
    """An axis-aligned rectangle in the battery frame's xy plane [m]."""

    x_min: Coordinate
    x_max: Coordinate
    y_min: Coordinate
    y_max: Coordinate

    @model_validator(mode="after")
    def _check(self) -> Region:
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min {self.x_min} must be below x_max {self.x_max}")
        if not self.y_min < self.y_max:
            raise ValueError(f"y_min {self.y_min} must be below y_max {self.y_max}")
        return self

    def contains(self, x: float, y: float, pad_m: float = 0.0) -> bool:
        return (
            self.x_min - pad_m <= x <= self.x_max + pad_m
            and self.y_min - pad_m <= y <= self.y_max + pad_m
        )

    def within(self, hx: float, hy: float) -> bool:
        """Whether it lies inside the rectangle |x| <= hx, |y| <= hy."""
        eps = 1e-9
        return (
            -hx - eps <= self.x_min
            and self.x_max <= hx + eps
            and -hy - eps <= self.y_min
            and self.y_max <= hy + eps
        )


class PanelKind(StrEnum):
    """A part of the cover at its own height: above the main panel (`raised`), a level of a
    stepped cover (`step`, e.g. a raised rear section over a second module layer), or below it
    (`recess`)."""

    RAISED = "raised"
    STEP = "step"
    RECESS = "recess"


class CoverPanel(_Model):
    """A rectangle of the cover at height `top_z_m` (its top surface) [m]. Later panels are drawn
    over earlier ones where they overlap."""

    name: Label
    kind: PanelKind
    region: Region
    top_z_m: Height = Field(description="height of the panel's top surface [m]")


class CoverFinish(StrEnum):
    """How the cover's surface answers light (the twin's material; the depth camera's dropouts
    are worst on glossy paint)."""

    PAINTED = "painted"  # glossy painted steel (the Ioniq 5's dark cover)
    STEEL = "steel"  # bare or zinc-coated steel
    ALUMINIUM = "aluminium"  # bare aluminium sheet or casting
    COMPOSITE = "composite"  # sheet moulding compound, matte


class CoverMaterial(_Model):
    """The cover's material (free text), finish and colour (linear RGBA in [0, 1])."""

    material: Label = "painted steel"
    finish: CoverFinish = CoverFinish.PAINTED
    rgba: tuple[Unit, Unit, Unit, Unit] = (0.045, 0.05, 0.055, 1.0)
    beads: bool = Field(True, description="stiffening beads along the main panel")
    warning_label: bool = Field(True, description="a yellow high-voltage label on the panel")


class CoverProfile(_Model):
    """The top cover's height profile. The perimeter flange (where the rim fasteners go into the
    tray) runs `flange_width_m` in from the outline at `flange_z_m`; inside it the main panel's
    top is at `top_z_m`; `panels` rise above it, step it or sink below it. `null` flange values are
    taken from the rim fasteners' poses (as the Ioniq 5's are, from its scan); a `null` top is the
    outline's height."""

    top_z_m: Height | None = None
    flange_z_m: Height | None = None
    flange_width_m: Annotated[float, Field(gt=0, le=0.3, allow_inf_nan=False)] | None = None
    panels: list[CoverPanel] = Field(default_factory=list, max_length=64)
    material: CoverMaterial = CoverMaterial()


class FastenerType(_Model):
    """A kind of fastener on this pack: `name` is what the patterns refer to; `label` the plan's
    open-vocabulary text (default: the kind)."""

    name: Identifier
    kind: Literal["screw", "nut", "bolt"]
    label: Label | None = None
    drive: Literal["hex", "hex_socket", "torx", "phillips", "slotted"] | None = "hex"
    thread: Literal["M6", "M8", "M10", "M12", "M14"] | None = None
    torque_nm: Annotated[float, Field(gt=0, le=500, allow_inf_nan=False)] | None = None
    socket_size_m: Annotated[float, Field(gt=0, le=0.05, allow_inf_nan=False)] | None = None
    thread_length_m: Annotated[float, Field(gt=0, le=0.5, allow_inf_nan=False)] | None = None

    @property
    def text(self) -> str:
        return self.label or self.kind


class _Group(_Model):
    step: Identifier = Field(description="the id of the step (in `steps`) that removes them")
    type: Identifier | None = Field(None, description="a `fastener_types` name (one type)")
    types: list[Identifier] = Field(
        default_factory=list,
        max_length=16,
        description="types in turn along the pattern (a mix), instead of `type`",
    )

    @model_validator(mode="after")
    def _one_type(self):
        if (self.type is None) == (not self.types):
            raise ValueError("give either 'type' or 'types' (a mix, in turn along the pattern)")
        return self

    def type_at(self, k: int) -> str:
        return self.type if self.type is not None else self.types[k % len(self.types)]


class RimPattern(_Group):
    """Fasteners along the rim, `inset_m` in from the outline, either `count` of them or one every
    `pitch_m`, spread evenly on each side (`sides` of north +y, south -y, east +x, west -x); the
    corners are left `corner_m` clear along each edge."""

    pattern: Literal["rim"]
    inset_m: Annotated[float, Field(gt=0, le=0.3, allow_inf_nan=False)]
    pitch_m: Annotated[float, Field(gt=0, le=2.0, allow_inf_nan=False)] | None = None
    count: Annotated[int, Field(ge=1, le=2000)] | None = None
    corner_m: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = 0.04
    sides: list[Literal["north", "south", "east", "west"]] = Field(
        default_factory=lambda: ["north", "south", "east", "west"], min_length=1, max_length=4
    )

    @model_validator(mode="after")
    def _check(self) -> RimPattern:
        if (self.pitch_m is None) == (self.count is None):
            raise ValueError("give either 'pitch_m' or 'count'")
        dup = [s for s, n in Counter(self.sides).items() if n > 1]
        if dup:
            raise ValueError(f"sides listed twice: {dup}")
        return self


class GridPattern(_Group):
    """`rows` x `columns` fasteners spread evenly over `region` (corners included when there are
    two or more a row)."""

    pattern: Literal["grid"]
    region: Region
    rows: Annotated[int, Field(ge=1, le=100)]
    columns: Annotated[int, Field(ge=1, le=100)]


class PointsPattern(_Group):
    """Fasteners at given (x, y) [m]."""

    pattern: Literal["points"]
    points: list[tuple[Coordinate, Coordinate]] = Field(min_length=1, max_length=2000)


FastenerGroup = Annotated[RimPattern | GridPattern | PointsPattern, Field(discriminator="pattern")]


class PartCount(_Model):
    """Parts of a later step whose count (and kind) is known but not their place: they go into
    the plan without a pose, to be registered by a scan."""

    label: Label
    kind: Literal[
        "screw", "nut", "bolt", "busbar", "cable", "wire_harness", "module", "connector", "other"
    ]
    count: Annotated[int, Field(ge=0, le=10_000)]
    fastener_type: Identifier | None = Field(None, description="a `fastener_types` name")


class PackStep(_Model):
    """A disassembly step of this pack model (the plan's `Step` without its parts: the parts come
    from the fastener groups naming it, `parts`, and for the `removes_cover` step the cover)."""

    id: Identifier
    name: Label
    description: Text = ""
    actor: Literal["robot", "human", "both"] = "robot"
    hazards: list[
        Literal["high_voltage", "heavy_lift", "sharp_edges", "pinch_point", "chemical"]
    ] = Field(default_factory=list, max_length=5)
    tool: str | None = Field(None, max_length=200)
    removes_cover: bool = Field(False, description="this step lifts the top cover off")
    parts: list[PartCount] = Field(default_factory=list, max_length=100)
    manual_time_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    manual_workers: Annotated[int, Field(ge=1, le=100)] | None = None


class Interior(_Model):
    """What lies under the cover: the module grid (along x, across y) and how far below the main
    panel's top the module tops are [m]."""

    module_grid: tuple[Annotated[int, Field(ge=1, le=64)], Annotated[int, Field(ge=1, le=16)]] = (
        16,
        2,
    )
    depth_m: Annotated[float, Field(gt=0, le=0.5, allow_inf_nan=False)] = 0.06


class PackDescription(_Model):
    """One pack model (see the module docstring)."""

    format: Literal["rapid.pack/1"] = PACK_FORMAT
    id: Identifier = Field(description="the pack model, e.g. 'hyundai_ioniq5'")
    name: Label
    synthetic: bool = Field(
        False, description="true: a made-up layout (say in `modelled_on` what it resembles)"
    )
    modelled_on: Text = ""
    description: Text = ""
    outline: Outline
    mass_kg: Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False)] | None = None
    voltage_v: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] | None = None
    cover: CoverProfile = CoverProfile()
    fastener_types: list[FastenerType] = Field(default_factory=list, max_length=64)
    fasteners: list[FastenerGroup] = Field(default_factory=list, max_length=256)
    steps: list[PackStep] = Field(default_factory=list, max_length=100)
    interior: Interior = Interior()

    @model_validator(mode="after")
    def _cross_check(self) -> PackDescription:
        from rapid.plan.pack_checks import pack_problems

        problems = pack_problems(self)
        if problems:
            path, msg = problems[0]
            raise PlanError(msg, path=path, errors=problems)
        return self

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def top_z_m(self) -> float:
        """The main panel's top [m]."""
        return self.cover.top_z_m if self.cover.top_z_m is not None else self.outline.height_m

    def surface_z(self, x: float, y: float) -> float | None:
        """The cover's nominal top at (x, y) in the battery frame (None: off the pack) [m]. The
        flange band uses `flange_z_m` (the main panel's top when it is not given)."""
        hx, hy = 0.5 * self.outline.length_m, 0.5 * self.outline.width_m
        if abs(x) > hx + 1e-9 or abs(y) > hy + 1e-9:
            return None
        z = self.top_z_m
        fw = self.cover.flange_width_m
        if fw is not None and (abs(x) >= hx - fw or abs(y) >= hy - fw):
            z = self.cover.flange_z_m if self.cover.flange_z_m is not None else z
        for panel in self.cover.panels:
            if panel.region.contains(x, y):
                z = panel.top_z_m
        return z

    def fastener_positions(self) -> list[tuple[int, int, str, float, float]]:
        """Every fastener of the groups: (group index, index in the group, type name, x, y) [m]."""
        out = []
        for g, group in enumerate(self.fasteners):
            for k, (x, y) in enumerate(_positions(self, group)):
                out.append((g, k, group.type_at(k), x, y))
        return out

    def fastener_type(self, name: str) -> FastenerType:
        for t in self.fastener_types:
            if t.name == name:
                return t
        raise KeyError(
            f"no fastener type {name!r}; types are {[t.name for t in self.fastener_types]}"
        )

    def cover_step(self) -> PackStep | None:
        return next((s for s in self.steps if s.removes_cover), None)


def _spread(a: float, b: float, n: int) -> list[float]:
    if n <= 0:
        return []
    if n == 1:
        return [0.5 * (a + b)]
    return [float(v) for v in np.linspace(a, b, n)]


def _positions(pack: PackDescription, group) -> list[tuple[float, float]]:
    """The (x, y) of a group's fasteners, in pattern order [m]."""
    if isinstance(group, PointsPattern):
        return [(float(x), float(y)) for x, y in group.points]
    if isinstance(group, GridPattern):
        r = group.region
        return [
            (x, y)
            for y in _spread(r.y_min, r.y_max, group.rows)
            for x in _spread(r.x_min, r.x_max, group.columns)
        ]
    hx = 0.5 * pack.outline.length_m - group.inset_m
    hy = 0.5 * pack.outline.width_m - group.inset_m
    if hx <= group.corner_m or hy <= group.corner_m:
        return []
    sides = {
        # side: (start, end) of the edge, anticlockwise seen from above
        "south": ((-hx, -hy), (hx, -hy)),
        "east": ((hx, -hy), (hx, hy)),
        "north": ((hx, hy), (-hx, hy)),
        "west": ((-hx, hy), (-hx, -hy)),
    }
    chosen = [s for s in ("south", "east", "north", "west") if s in group.sides]
    lengths = {s: math.dist(*sides[s]) - 2 * group.corner_m for s in chosen}
    if group.count is not None:
        total = sum(max(v, 0.0) for v in lengths.values())
        # share the count among the sides by length, the remainder to the longest
        counts = {
            s: int(group.count * max(v, 0.0) / total) if total > 0 else 0
            for s, v in lengths.items()
        }
        rest = group.count - sum(counts.values())
        for s in sorted(chosen, key=lambda s: -lengths[s])[: max(rest, 0)]:
            counts[s] += 1
    else:
        counts = {
            s: max(int(math.floor(v / group.pitch_m + 1e-9)) + 1, 1) for s, v in lengths.items()
        }
    out = []
    for s in chosen:
        (x0, y0), (x1, y1) = sides[s]
        L = math.dist((x0, y0), (x1, y1))
        ux, uy = (x1 - x0) / L, (y1 - y0) / L
        for t in _spread(group.corner_m, L - group.corner_m, counts[s]):
            out.append((x0 + ux * t, y0 + uy * t))
    return out
