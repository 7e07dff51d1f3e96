"""What each kind of part looks like: a few coloured primitives in the part's own frame.

The part frame (every label): origin at the top of the part on its axis (the point a socket or a
camera sees first), z out of the surface the part sits on, x along the part's length where it has
one (busbar, orange cover). Units: m.

An `Appearance` has two sets of `Shape`s: `body` moves with the part (it rises as a fastener is
backed out and disappears when the part is removed); `seat` belongs to the pack and stays where the
part was seated (the threaded stud under a nut, the hole under a screw), so a removed or missing
fastener leaves what a real one leaves. Sizes and colours are jittered per instance (seeded) so a
detector trained on the twin does not learn one exact shade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rapid.errors import ValidationError

__all__ = [
    "Finish",
    "Shape",
    "Appearance",
    "ThreadSpec",
    "APPEARANCE_LABELS",
    "appearance_for",
    "thread_for",
    "class_label_of",
    "CLASS_LABELS",
    "METRIC_COARSE_PITCH_M",
    "nominal_height_m",
    "NOMINAL_HEIGHT_M",
    "LOOK_THREAD",
    "thread_scale",
    "scaled",
]

ShapeKind = Literal["box", "cylinder", "hex"]
Finish = Literal["steel", "zinc", "dark", "copper", "plastic", "rubber", "aluminium"]

# Material response per finish: (specular, shininess). Dark painted steel is glossy (the reflective
# cover the research's depth camera struggled with); plastic is matte.
FINISH_MATERIAL: dict[str, tuple[float, float]] = {
    "steel": (0.45, 0.6),
    "zinc": (0.4, 0.5),
    "dark": (0.8, 0.9),
    "copper": (0.45, 0.6),
    "plastic": (0.15, 0.2),
    "rubber": (0.05, 0.05),
    "aluminium": (0.35, 0.3),  # bare sheet: a broad, soft highlight
}


@dataclass(frozen=True)
class Shape:
    """One primitive in the part frame.

    kind: `box` (size = half extents x, y, z), `cylinder` (size = radius, half height) or `hex`
    (a hexagonal prism; size = across-flats / 2, half height); pos: centre in the part frame [m];
    yaw_rad: rotation about the part's z; rgba in [0, 1]; finish: material response.
    """

    kind: ShapeKind
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    finish: Finish = "steel"
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class ThreadSpec:
    """A fastener's thread as the twin models it: pitch [m]; `engaged_m` of thread to back out
    before the part is free; class 8.8-style tightening torque [N m]."""

    pitch_m: float
    engaged_m: float
    tightening_torque_nm: float

    @property
    def turns_to_free(self) -> float:
        return self.engaged_m / self.pitch_m


@dataclass(frozen=True)
class Appearance:
    """A part's look: `body` shapes (move with the part), `seat` shapes (stay with the pack), the
    footprint radius [m] (for seats and overlap checks) and the height of the body [m]."""

    label: str
    body: tuple[Shape, ...]
    seat: tuple[Shape, ...] = ()
    radius_m: float = 0.01
    height_m: float = 0.005
    yaw_rad: float = 0.0
    tags: dict = field(default_factory=dict)


APPEARANCE_LABELS: tuple[str, ...] = (
    "bolt",
    "busbar",
    "interior screw",
    "nut",
    "orange cover",
    "screw",
    "screw hole",
    "large screw",
    "module screw",
    "small busbar",
    "large busbar",
    "controller busbar",
    "cable",
    "wire harness",
    "battery module",
    "top cover",
    "other",
)
"""Looks this module draws: the detector's seven classes (DESIGN.md) and the plan's other parts."""

_HOLE_RGBA = (0.015, 0.015, 0.018, 1.0)
_RIM_RGBA = (0.42, 0.43, 0.45, 1.0)
_EPS = 0.0002  # decals sit this far above the face they decorate [m]


def _jitter_rgba(rng: np.random.Generator, rgba: tuple[float, ...], s: float = 0.04) -> tuple:
    r, g, b, a = rgba
    k = 1.0 + rng.normal(0.0, s)  # brightness
    d = rng.normal(0.0, 0.3 * s, size=3)  # hue
    return tuple(float(np.clip(c * k + e, 0.0, 1.0)) for c, e in zip((r, g, b), d, strict=True)) + (
        a,
    )


def _shade(rgba: tuple, k: float) -> tuple:
    """The same colour, darker (k < 1) or lighter."""
    return tuple(min(1.0, c * k) for c in rgba[:3]) + (rgba[3],)


def _hole(r_hole: float, z_face: float, rim: float = 1.3) -> tuple[Shape, ...]:
    """A dark hole with a bare-metal rim, as decals on a face at height z_face."""
    return (
        Shape(
            "cylinder", (r_hole * rim, _EPS / 2, 0), (0, 0, z_face + _EPS / 2), _RIM_RGBA, "steel"
        ),
        Shape("cylinder", (r_hole, _EPS, 0), (0, 0, z_face + _EPS), _HOLE_RGBA, "rubber"),
    )


def _hex_recess(af: float, yaw: float, z: float) -> Shape:
    return Shape("hex", (af / 2, _EPS, 0), (0, 0, z + _EPS), _HOLE_RGBA, "rubber", yaw)


def _cross_recess(length: float, width: float, yaw: float, z: float) -> tuple[Shape, ...]:
    return (
        Shape("box", (length / 2, width / 2, _EPS), (0, 0, z + _EPS), _HOLE_RGBA, "rubber", yaw),
        Shape(
            "box",
            (length / 2, width / 2, _EPS),
            (0, 0, z + _EPS),
            _HOLE_RGBA,
            "rubber",
            yaw + math.pi / 2,
        ),
    )


def _nut(rng: np.random.Generator) -> Appearance:
    """M8 flange nut (13 mm across flats) on a threaded stud that stands 2 mm proud."""
    yaw = float(rng.uniform(0, math.pi / 3))
    af = 0.013 * (1 + rng.normal(0, 0.01))
    h_hex, h_flange, proud = 0.0065, 0.0015, 0.002
    steel = _jitter_rgba(rng, (0.55, 0.56, 0.59, 1.0))
    h = h_hex + h_flange
    body = (
        Shape(
            "cylinder",
            (0.0085, h_flange / 2, 0),
            (0, 0, -h + h_flange / 2),
            _shade(steel, 0.75),
            "steel",
        ),
        Shape("hex", (af / 2, h_hex / 2, 0), (0, 0, -h_hex / 2), steel, "steel", yaw),
        Shape(
            "cylinder",
            (0.0050, _EPS, 0),
            (0, 0, _EPS),
            _jitter_rgba(rng, (0.32, 0.32, 0.34, 1.0)),
            "steel",
        ),
    )
    stud = _jitter_rgba(rng, (0.58, 0.54, 0.38, 1.0))  # yellow-passivated zinc
    seat = (Shape("cylinder", (0.0039, (h + proud) / 2, 0), (0, 0, (proud - h) / 2), stud, "zinc"),)
    return Appearance("nut", body, seat, radius_m=0.0085, height_m=h, yaw_rad=yaw)


def _screw(rng: np.random.Generator) -> Appearance:
    """M6 flanged button-head screw with a hex socket; a dark 6.6 mm hole when it is gone."""
    yaw = float(rng.uniform(0, math.pi / 3))
    r_head = 0.0055 * (1 + rng.normal(0, 0.01))
    h_head, h_flange = 0.003, 0.001
    h = h_head + h_flange
    steel = _jitter_rgba(rng, (0.5, 0.51, 0.55, 1.0))
    body = (
        Shape(
            "cylinder",
            (0.0070, h_flange / 2, 0),
            (0, 0, -h + h_flange / 2),
            _shade(steel, 0.75),
            "steel",
        ),
        Shape("cylinder", (r_head, h_head / 2, 0), (0, 0, -h_head / 2), steel, "steel"),
        _hex_recess(0.004, yaw, 0.0),
    )
    return Appearance("screw", body, _hole(0.0033, -h), radius_m=0.007, height_m=h, yaw_rad=yaw)


def _bolt(rng: np.random.Generator) -> Appearance:
    """M10 hex flange bolt (16 mm across flats) with a washer face; a 11 mm hole when gone."""
    yaw = float(rng.uniform(0, math.pi / 3))
    h_hex, h_flange = 0.0075, 0.002
    h = h_hex + h_flange
    steel = _jitter_rgba(rng, (0.5, 0.5, 0.53, 1.0))
    body = (
        Shape(
            "cylinder",
            (0.0105, h_flange / 2, 0),
            (0, 0, -h + h_flange / 2),
            _shade(steel, 0.7),
            "steel",
        ),
        Shape("hex", (0.008, h_hex / 2, 0), (0, 0, -h_hex / 2), steel, "steel", yaw),
        # the head's stamped grade marking: a slightly darker disc
        Shape(
            "cylinder",
            (0.0045, _EPS, 0),
            (0, 0, _EPS),
            _jitter_rgba(rng, (0.36, 0.36, 0.38, 1.0)),
            "steel",
        ),
    )
    return Appearance("bolt", body, _hole(0.0055, -h), radius_m=0.011, height_m=h, yaw_rad=yaw)


def _interior_screw(rng: np.random.Generator) -> Appearance:
    """M5 pan-head screw with a cross recess, bright zinc, as used inside the pack."""
    yaw = float(rng.uniform(0, math.pi / 2))
    h = 0.0035
    zinc = _jitter_rgba(rng, (0.62, 0.64, 0.68, 1.0))
    body = (
        Shape("cylinder", (0.0045, h / 2, 0), (0, 0, -h / 2), zinc, "zinc"),
        *_cross_recess(0.005, 0.0011, yaw, 0.0),
    )
    return Appearance(
        "interior screw", body, _hole(0.0027, -h), radius_m=0.0045, height_m=h, yaw_rad=yaw
    )


def _busbar(rng: np.random.Generator) -> Appearance:
    """A copper busbar, 90 x 22 x 3 mm, with a bolt hole near each end."""
    L = 0.09 * (1 + rng.normal(0, 0.03))
    W, T = 0.022, 0.003
    copper = _jitter_rgba(rng, (0.72, 0.38, 0.18, 1.0), 0.05)
    body = [Shape("box", (L / 2, W / 2, T / 2), (0, 0, -T / 2), copper, "copper")]
    for x in (-0.38 * L, 0.38 * L):
        body.append(Shape("cylinder", (0.0045, _EPS, 0), (x, 0, _EPS), _HOLE_RGBA, "rubber"))
    return Appearance("busbar", tuple(body), (), radius_m=L / 2, height_m=T)


def _orange_cover(rng: np.random.Generator) -> Appearance:
    """An orange high-voltage connector cover, 70 x 45 x 18 mm, with a raised lid and two ribs."""
    L, W, H = 0.07 * (1 + rng.normal(0, 0.03)), 0.045, 0.018
    orange = _jitter_rgba(rng, (0.98, 0.42, 0.04, 1.0), 0.05)
    body = (
        Shape(
            "box", (L / 2, W / 2, (H - 0.003) / 2), (0, 0, -H + (H - 0.003) / 2), orange, "plastic"
        ),
        Shape("box", (L / 2 - 0.004, W / 2 - 0.004, 0.0015), (0, 0, -0.0015), orange, "plastic"),
        Shape(
            "box",
            (L / 2 - 0.008, 0.002, 0.0005),
            (0, -0.008, 0.0005),
            _jitter_rgba(rng, (0.9, 0.36, 0.03, 1.0)),
            "plastic",
        ),
        Shape(
            "box",
            (L / 2 - 0.008, 0.002, 0.0005),
            (0, 0.008, 0.0005),
            _jitter_rgba(rng, (0.9, 0.36, 0.03, 1.0)),
            "plastic",
        ),
    )
    return Appearance("orange cover", body, (), radius_m=L / 2, height_m=H)


def _screw_hole(rng: np.random.Generator) -> Appearance:
    """An empty 8 mm hole in the cover (a seat without a body)."""
    r = 0.004 * (1 + rng.normal(0, 0.03))
    return Appearance("screw hole", (), _hole(r, 0.0), radius_m=1.3 * r, height_m=0.0)


def _large_screw(rng: np.random.Generator) -> Appearance:
    """The cover's large screws: M10 hex flange bolts, as the detector's `bolt`."""
    look = _bolt(rng)
    return Appearance(
        "large screw", look.body, look.seat, look.radius_m, look.height_m, look.yaw_rad
    )


def _module_screw(rng: np.random.Generator) -> Appearance:
    look = _interior_screw(rng)
    return Appearance(
        "module screw", look.body, look.seat, look.radius_m, look.height_m, look.yaw_rad
    )


def _sized_busbar(label: str, length_m: float):
    def build(rng: np.random.Generator) -> Appearance:
        L = length_m * (1 + rng.normal(0, 0.02))
        W, T = (0.03, 0.004) if length_m > 0.12 else (0.022, 0.003)
        copper = _jitter_rgba(rng, (0.72, 0.38, 0.18, 1.0), 0.05)
        body = [Shape("box", (L / 2, W / 2, T / 2), (0, 0, -T / 2), copper, "copper")]
        for x in (-0.5 * L + 0.012, 0.5 * L - 0.012):
            body.append(Shape("cylinder", (0.0045, _EPS, 0), (x, 0, _EPS), _HOLE_RGBA, "rubber"))
        return Appearance(label, tuple(body), (), radius_m=L / 2, height_m=T)

    return build


def _cable(rng: np.random.Generator) -> Appearance:
    """An orange high-voltage cable lying along x, 0.6 m, 24 mm thick, with a lug at each end."""
    L, r = 0.6 * (1 + rng.normal(0, 0.03)), 0.012
    orange = _jitter_rgba(rng, (0.95, 0.4, 0.05, 1.0), 0.05)
    body = [Shape("box", (L / 2, r, r), (0, 0, -r), orange, "rubber")]
    for x in (-L / 2 - 0.012, L / 2 + 0.012):
        body.append(
            Shape(
                "box", (0.014, 0.012, 0.002), (x, 0, -2 * r + 0.002), _shade(orange, 0.6), "copper"
            )
        )
    return Appearance("cable", tuple(body), (), radius_m=L / 2, height_m=2 * r)


def _wire_harness(rng: np.random.Generator) -> Appearance:
    """A black sense-wire harness, 0.4 m, with a white connector at one end."""
    L, r = 0.4 * (1 + rng.normal(0, 0.05)), 0.004
    black = _jitter_rgba(rng, (0.05, 0.05, 0.05, 1.0), 0.1)
    body = (
        Shape("box", (L / 2, r, r), (0, 0, -r), black, "rubber"),
        Shape("box", (0.012, 0.008, 0.006), (L / 2, 0, -0.006), (0.9, 0.9, 0.86, 1.0), "plastic"),
    )
    return Appearance("wire harness", body, (), radius_m=L / 2, height_m=2 * r)


def _battery_module(
    rng: np.random.Generator, size_m: tuple[float, float] | None = None
) -> Appearance:
    """A module's lid: a dark blue-grey plate (footprint `size_m`, default 0.12 x 0.5 m) with a
    white label."""
    lx, ly = size_m or (0.12, 0.5)
    lid = _jitter_rgba(rng, (0.17, 0.2, 0.27, 1.0), 0.03)
    body = (
        Shape("box", (lx / 2 - 0.004, ly / 2 - 0.004, 0.0005), (0, 0, -0.0005), lid, "plastic"),
        Shape(
            "box", (0.025, 0.04, 0.0002), (0, 0.25 * ly, 0.0002), (0.85, 0.86, 0.84, 1), "plastic"
        ),
    )
    return Appearance("battery module", body, (), radius_m=0.5 * max(lx, ly), height_m=0.001)


def _top_cover(rng: np.random.Generator) -> Appearance:
    """The top cover is drawn by the scene from `CoverGeometry`; as a part it has no shapes."""
    del rng
    return Appearance("top cover", (), (), radius_m=0.0, height_m=0.0)


def _generic(rng: np.random.Generator) -> Appearance:
    grey = _jitter_rgba(rng, (0.4, 0.4, 0.42, 1.0))
    body = (Shape("box", (0.02, 0.015, 0.005), (0, 0, -0.005), grey, "plastic"),)
    return Appearance("other", body, (), radius_m=0.02, height_m=0.01)


_BUILDERS = {
    "nut": _nut,
    "screw": _screw,
    "bolt": _bolt,
    "interior screw": _interior_screw,
    "busbar": _busbar,
    "orange cover": _orange_cover,
    "screw hole": _screw_hole,
    "large screw": _large_screw,
    "module screw": _module_screw,
    "small busbar": _sized_busbar("small busbar", 0.07),
    "large busbar": _sized_busbar("large busbar", 0.25),
    "controller busbar": _sized_busbar("controller busbar", 0.15),
    "cable": _cable,
    "wire harness": _wire_harness,
    "battery module": _battery_module,
    "top cover": _top_cover,
    "other": _generic,
}

CLASS_LABELS: dict[str, str] = {
    "bolt": "bolt",
    "large screw": "bolt",
    "busbar": "busbar",
    "small busbar": "busbar",
    "large busbar": "busbar",
    "controller busbar": "busbar",
    "interior screw": "interior screw",
    "module screw": "interior screw",
    "nut": "nut",
    "orange cover": "orange cover",
    "screw": "screw",
    "screw hole": "screw hole",
}
"""Look -> the detector's class (DESIGN.md vocabulary); looks not listed are no detector class."""

_THREADS: dict[str, ThreadSpec] = {
    # M8 x 1.25 nut: backs off its 6.5 + 1.5 mm height plus the 2 mm the stud stands proud.
    "nut": ThreadSpec(pitch_m=0.00125, engaged_m=0.010, tightening_torque_nm=25.0),
    "screw": ThreadSpec(pitch_m=0.001, engaged_m=0.010, tightening_torque_nm=10.0),
    "bolt": ThreadSpec(pitch_m=0.0015, engaged_m=0.015, tightening_torque_nm=49.0),
    "interior screw": ThreadSpec(pitch_m=0.0008, engaged_m=0.008, tightening_torque_nm=5.0),
    "large screw": ThreadSpec(pitch_m=0.0015, engaged_m=0.015, tightening_torque_nm=49.0),
    "module screw": ThreadSpec(pitch_m=0.001, engaged_m=0.012, tightening_torque_nm=10.0),
}

METRIC_COARSE_PITCH_M: dict[str, float] = {
    "M6": 0.001,
    "M8": 0.00125,
    "M10": 0.0015,
    "M12": 0.00175,
    "M14": 0.002,
}


def appearance_for(
    label: str, rng: np.random.Generator, size_m: tuple[float, float] | None = None
) -> Appearance:
    """The look of one instance of `label` (one of `APPEARANCE_LABELS`), jittered from `rng`.
    (`label` here is the look's name; `rapid.twin.plan_parts` maps a plan's labels onto looks.)"""
    try:
        builder = _BUILDERS[label]
    except KeyError:
        raise ValidationError(
            f"no appearance for label {label!r}; known: {', '.join(APPEARANCE_LABELS)}",
            path="label",
        ) from None
    if label == "battery module":
        return _battery_module(rng, size_m)
    return builder(rng)


NOMINAL_HEIGHT_M: dict[str, float] = {
    "nut": 0.008,
    "screw": 0.004,
    "bolt": 0.0095,
    "interior screw": 0.0035,
    "busbar": 0.003,
    "orange cover": 0.018,
    "screw hole": 0.0,
    "large screw": 0.0095,
    "module screw": 0.0035,
    "battery module": 0.001,
    "small busbar": 0.003,
    "large busbar": 0.004,
    "controller busbar": 0.004,
    "cable": 0.024,
    "wire harness": 0.008,
}


def nominal_height_m(label: str) -> float:
    """How far a part's top stands above the surface it sits on (before jitter) [m]."""
    return NOMINAL_HEIGHT_M.get(label, 0.0)


def thread_for(label: str) -> ThreadSpec | None:
    """The thread of a fastener look, None for parts that are not screwed (busbar, hole, ...)."""
    return _THREADS.get(label)


def class_label_of(look: str) -> str | None:
    """The detector class of a look (`"large screw"` -> `"bolt"`), None if it is no class."""
    return CLASS_LABELS.get(look)


LOOK_THREAD: dict[str, str] = {
    "nut": "M8",
    "screw": "M6",
    "bolt": "M10",
    "large screw": "M10",
}
"""The thread size each fastener look is drawn at (its head sizes are that thread's)."""

_THREAD_DIAMETER_M = {"M6": 0.006, "M8": 0.008, "M10": 0.010, "M12": 0.012, "M14": 0.014}


def thread_scale(look: str, thread: str | None) -> float:
    """How much larger than drawn a look's head is at `thread` (heads scale with the thread's
    diameter: an M6 flange nut is 0.75 of the M8 one); 1 when either is unknown."""
    base = LOOK_THREAD.get(look)
    if base is None or thread is None or thread not in _THREAD_DIAMETER_M:
        return 1.0
    return _THREAD_DIAMETER_M[thread] / _THREAD_DIAMETER_M[base]


def scaled(look: Appearance, k: float) -> Appearance:
    """The same look `k` times as large (every shape's size and place, the radius, the height)."""
    if k == 1.0:
        return look

    def shape(sh: Shape) -> Shape:
        size = tuple(float(v) * k for v in sh.size)
        pos = tuple(float(v) * k for v in sh.pos)
        return Shape(sh.kind, size, pos, sh.rgba, sh.finish, sh.yaw_rad)

    return Appearance(
        look.label,
        tuple(shape(sh) for sh in look.body),
        tuple(shape(sh) for sh in look.seat),
        radius_m=look.radius_m * k,
        height_m=look.height_m * k,
        yaw_rad=look.yaw_rad,
        tags=dict(look.tags),
    )
