"""The cell and the robot as MJCF, generated from the `CellSpec` (DESIGN.md, principle 1).

`build_cell_mjcf(spec, parts=None, cover=True) -> str` returns one MuJoCo model of the whole cell:
the gantry arch and its rail, the carriage plate on the prismatic gantry joint, the UR16e hanging
from it on its six revolute joints, the nut-runner with its extension and socket, the wrist camera,
the table and the battery pack (body and top cover), and optionally the plan's parts as small
cylinders standing on the pack. The motion package's collision model and the twin's rendered scene
are both built on it; the twin adds visual detail (materials, lights, the render camera).

Frames (all exact: the body frames equal `rapid.kinematics.fk.forward_kinematics`):

| body | frame | parent | joint |
| --- | --- | --- | --- |
| `arch` | world (static rail beam, cross beams and four legs) | world | - |
| `table`, `battery` | world / `battery` (pack footprint centre) | world | - |
| `parts` | world (one geom per part) | world | - |
| `gantry` | `gantry` (plate underside) | world | `gantry_joint` (slide, q0 [m]) |
| `ur_base` | `ur_base` (DH base, z down the arm's joint-1 axis) | `gantry` | - |
| `link1`..`link6` | DH frames 1..6 | previous link | `shoulder_pan_joint` .. `wrist_3_joint` |
| `tool0` | UR flange (= `link6`) | `link6` | - |
| `tcp` | socket tip, z = approach | `tool0` | - |
| `camera` | colour optical frame (z forward, x right, y down) | `tool0` | - |

Joint names equal `rapid.cell.urdf.JOINT_NAMES`; `qpos` is `q = [gantry_m, j1..j6]` in that order
(`qpos` addresses 0..6). Each revolute joint is placed on its DH link body so that the body frame is
`T_{i-1} Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)` exactly (the hinge sits at the previous frame's
origin, about its z axis, expressed in the link's own frame).

Geom names (stable): `floor`; `arch_rail`, `arch_beam_{0,1}`, `arch_leg_{0..3}`; `table`;
`battery_body`, `battery_cover` (absent with `cover=False`); `part/<name>` per part; `gantry_plate`,
`gantry_carriage`, `gantry_riser`; `base`; `link1_pan`, `link1_shoulder`; `link2_upper_arm`,
`link2_elbow`; `link3_forearm`, `link3_wrist1`; `link4_wrist2`; `link5_wrist3`; `tool_mount`,
`tool_body`, `tool_extension`, `tool_socket`, `camera_bracket`, `camera_body`. Robot geoms are
capsules and boxes only (MuJoCo's analytic colliders; cylinders go through its slower general
convex collider).

Collision classes: environment geoms have `contype=2 conaffinity=1`, robot geoms (carriage, arm,
tool, camera) `contype=1 conaffinity=7`, part geoms `contype=4 conaffinity=0` (`PART_CONTYPE`): the
environment and the parts never collide with each other, the robot collides with both and with
itself, and a caller can switch the parts off. Adjacent links are excluded (`<exclude>`), as are
the carriage on its rail and the pairs that touch by construction (`SELF_COLLISION_EXCLUDES`).

The robot's primitives and inertials come from `rapid.cell.shapes` (sizes and sources there; the
URDF export carries the same ones). Arch: rail beam 0.2 m wide above the carriage up to `arch_height_m`, cross beams and legs
(0.12 m square) outside the travel and `arch_width_m` apart. Table: the pack's footprint + 0.10 m
each side, a solid block up to `table_height_m`. Pack: `battery.size_m`, the top 12 mm the cover.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from rapid.cell.shapes import (
    CARRIAGE_HEIGHT_M,
    LINK_RADII_M,
    Capsule,
    Inertial,
    Shape,
    frame_along,
    robot_inertials,
    robot_shapes,
)
from rapid.cell.spec import CellSpec
from rapid.cell.urdf import ARM_JOINT_NAMES, JOINT_NAMES
from rapid.geometry import matrix_to_quat

__all__ = [
    "PartGeom",
    "CoverShape",
    "build_cell_mjcf",
    "JOINT_NAMES",
    "ARM_JOINT_NAMES",
    "ROBOT_BODIES",
    "ENV_CONTYPE",
    "ENV_CONAFFINITY",
    "ROBOT_CONTYPE",
    "ROBOT_CONAFFINITY",
    "PART_CONTYPE",
    "SELF_COLLISION_EXCLUDES",
    "LINK_RADII_M",
    "TABLE_MARGIN_M",
    "COVER_THICKNESS_M",
]

ENV_CONTYPE, ENV_CONAFFINITY = 2, 1
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 2 | 1 | 4
PART_CONTYPE, PART_CONAFFINITY = 4, 0

ROBOT_BODIES = ("gantry", "ur_base", "link1", "link2", "link3", "link4", "link5", "link6", "tool0")

# Pairs of bodies never checked against each other: joint neighbours, and pairs that touch by
# construction (the shoulder housing turns inside the base's outline; the wrist housings overlap).
SELF_COLLISION_EXCLUDES: tuple[tuple[str, str], ...] = (
    ("arch", "gantry"),
    ("gantry", "ur_base"),
    ("gantry", "link1"),
    ("ur_base", "link1"),
    ("ur_base", "link2"),
    ("link1", "link2"),
    ("link2", "link3"),
    ("link3", "link4"),
    ("link3", "link5"),
    ("link4", "link5"),
    ("link4", "tool0"),
    ("link5", "link6"),
    ("link5", "tool0"),
    ("link6", "tool0"),
)

TABLE_MARGIN_M = 0.10
"""The table's top extends this far beyond the pack's footprint on every side [m]."""
COVER_THICKNESS_M = 0.012
"""The top cover's thickness; it forms the top of the pack's outline `spec.battery.size_m` [m]."""

# Arch: rail beam cross-section, leg and cross-beam sections [m].
_RAIL_HALF_WIDTH, _RAIL_GAP = 0.10, 0.005
_LEG_HALF, _BEAM_HALF = 0.06, 0.06
_RAIL_END_MARGIN = 0.15


@dataclass(frozen=True)
class PartGeom:
    """A plan part as a small collision primitive: an upright cylinder whose base sits at
    `p_world` (the part's pose origin, on the surface it is fixed to) [m]."""

    name: str
    p_world: tuple[float, float, float]
    radius_m: float = 0.012
    height_m: float = 0.012


def _f(values: Iterable[float]) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _quat_wxyz(R: np.ndarray) -> str:
    x, y, z, w = matrix_to_quat(np.asarray(R, dtype=float)[:3, :3])
    return _f((w, x, y, z))


def _frame(T: np.ndarray) -> str:
    return f'pos="{_f(T[:3, 3])}" quat="{_quat_wxyz(T[:3, :3])}"'


def _geom(name: str, kind: str, group: str, **attrs: str) -> str:
    if group == "env":
        bits = f'contype="{ENV_CONTYPE}" conaffinity="{ENV_CONAFFINITY}"'
        cls = 'rgba="0.6 0.6 0.62 1"'
    elif group == "part":
        bits = f'contype="{PART_CONTYPE}" conaffinity="{PART_CONAFFINITY}"'
        cls = 'rgba="0.75 0.75 0.3 1"'
    else:
        bits = f'contype="{ROBOT_CONTYPE}" conaffinity="{ROBOT_CONAFFINITY}"'
        cls = 'rgba="0.3 0.5 0.8 1"'
    extra = " ".join(f'{k}="{v}"' for k, v in attrs.items())
    return f'<geom name="{name}" type="{kind}" {bits} {cls} {extra}/>'


def _capsule(name: str, p0: Sequence[float], p1: Sequence[float], r: float, group="robot") -> str:
    return _geom(name, "capsule", group, fromto=_f([*p0, *p1]), size=f"{r:.12g}")


def _box(name: str, T: np.ndarray, half: Sequence[float], group="env") -> str:
    return _geom(name, "box", group, pos=_f(T[:3, 3]), quat=_quat_wxyz(T), size=_f(half))


def _shape_geom(shape: Shape) -> str:
    if isinstance(shape, Capsule):
        return _capsule(shape.name, shape.p0, shape.p1, shape.radius_m)
    return _box(shape.name, shape.T, shape.half_m, group="robot")


def _inertial(inertial: Inertial) -> str:
    I = inertial.I  # noqa: E741
    full = _f((I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
    return f'<inertial pos="{_f(inertial.com_m)}" mass="{inertial.mass_kg:.12g}" fullinertia="{full}"/>'


def _dh_matrix(d: float, a: float, alpha: float) -> np.ndarray:
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, d], [0, 0, 0, 1.0]])


def _arch(spec: CellSpec) -> list[str]:
    """Rail beam above the carriage, two cross beams at its ends, four legs outside the envelope."""
    g = spec.gantry
    T0 = g.origin.matrix()
    axis_w = T0[:3, :3] @ g.axis.array()
    up = np.array([0.0, 0.0, 1.0])
    lateral = np.cross(up, axis_w)
    if np.linalg.norm(lateral) < 1e-6:  # a vertical axis: any horizontal lateral will do
        lateral = np.array([0.0, 1.0, 0.0])
    lateral /= np.linalg.norm(lateral)
    margin = 0.5 * max(g.plate_size_m[:2]) + _RAIL_END_MARGIN
    plate_top = T0[2, 3] + g.plate_size_m[2]
    rail_bottom = plate_top + CARRIAGE_HEIGHT_M + _RAIL_GAP
    top = g.arch_height_m
    z_mid = 0.5 * (rail_bottom + top)
    p_start = T0[:3, 3] - margin * axis_w
    p_end = T0[:3, 3] + (g.travel_m + margin) * axis_w
    out = []
    a, b = p_start.copy(), p_end.copy()
    a[2] = b[2] = z_mid
    T = frame_along(a, b, up)
    out.append(
        _box(
            "arch_rail",
            T,
            (0.5 * np.linalg.norm(b - a), _RAIL_HALF_WIDTH, 0.5 * (top - rail_bottom)),
        )
    )
    half_span = 0.5 * g.arch_width_m + _LEG_HALF
    for i, p in enumerate((p_start - _LEG_HALF * axis_w, p_end + _LEG_HALF * axis_w)):
        c0 = p - half_span * lateral
        c1 = p + half_span * lateral
        c0[2] = c1[2] = top - _BEAM_HALF
        T = frame_along(c0, c1, up)
        out.append(_box(f"arch_beam_{i}", T, (half_span + _LEG_HALF, _BEAM_HALF, _BEAM_HALF)))
        for j, side in enumerate((-1.0, 1.0)):
            foot = p + side * half_span * lateral
            T = np.eye(4)
            T[:3, :3] = (
                np.column_stack([axis_w, lateral, up]) if abs(axis_w[2]) < 0.9 else np.eye(3)
            )
            T[:3, 3] = (foot[0], foot[1], 0.5 * top)
            out.append(_box(f"arch_leg_{2 * i + j}", T, (_LEG_HALF, _LEG_HALF, 0.5 * top)))
    return out


@dataclass(frozen=True)
class CoverShape:
    """The top cover's surfaces in the `battery` frame [m]: a raised central panel whose top is at
    `top_z`, and a perimeter flange (the band the cover fasteners go through), `flange_width_m`
    wide, whose top is at `flange_z` and whose lip reaches `lip_m` past the pack's outline;
    `wall_m`: the horizontal run of the panel's side wall (it belongs to the panel). Each is a
    sheet `COVER_THICKNESS_M` thick under its surface. The pack model's cover, as the twin's
    cover geometry describes it (`rapid.run.twin_cell` passes it in); without one the cover is a
    flat box at the pack's full height, which lies above the flange."""

    top_z: float
    flange_z: float
    flange_width_m: float
    lip_m: float = 0.0
    wall_m: float = 0.02

    def __post_init__(self) -> None:
        vals = (self.top_z, self.flange_z, self.flange_width_m, self.lip_m, self.wall_m)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"cover shape needs finite values, got {vals}")
        if self.flange_width_m <= 0 or self.lip_m < 0 or self.wall_m < 0:
            raise ValueError(
                f"flange width must be > 0, lip and wall >= 0, got {self.flange_width_m}, "
                f"{self.lip_m}, {self.wall_m}"
            )


def _cover_geoms(spec: CellSpec, shape: CoverShape) -> list[str]:
    """The panel (`battery_cover`) and the four flange strips (`battery_cover_flange_{0..3}`)."""
    L, W, _ = spec.battery.size_m
    t = COVER_THICKNESS_M
    px = 0.5 * L - shape.flange_width_m  # the panel's footprint, its wall included
    py = 0.5 * W - shape.flange_width_m
    ox, oy = 0.5 * L + shape.lip_m, 0.5 * W + shape.lip_m
    out = []
    T = np.eye(4)
    T[2, 3] = shape.top_z - 0.5 * t
    out.append(_box("battery_cover", T, (px, py, 0.5 * t)))
    z = shape.flange_z - 0.5 * t
    # two strips along x over the whole length, two along y between them
    for i, (cx, cy, hx, hy) in enumerate(
        (
            (0.0, 0.5 * (py + oy), ox, 0.5 * (oy - py)),
            (0.0, -0.5 * (py + oy), ox, 0.5 * (oy - py)),
            (0.5 * (px + ox), 0.0, 0.5 * (ox - px), py),
            (-0.5 * (px + ox), 0.0, 0.5 * (ox - px), py),
        )
    ):
        T = np.eye(4)
        T[:3, 3] = (cx, cy, z)
        out.append(_box(f"battery_cover_flange_{i}", T, (hx, hy, 0.5 * t)))
    return out


def _battery(spec: CellSpec, cover: bool | CoverShape) -> tuple[list[str], list[str]]:
    b = spec.battery
    L, W, H = b.size_m
    T_wb = b.placement.matrix()
    table_h = b.table_height_m
    Tt = np.eye(4)
    Tt[:3, :3] = T_wb[:3, :3]
    Tt[:3, 3] = (T_wb[0, 3], T_wb[1, 3], 0.5 * table_h)
    table = [_box("table", Tt, (0.5 * L + TABLE_MARGIN_M, 0.5 * W + TABLE_MARGIN_M, 0.5 * table_h))]
    body_h = H - COVER_THICKNESS_M
    battery = [
        _box(
            "battery_body",
            np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.5 * body_h], [0, 0, 0, 1.0]]),
            (0.5 * L, 0.5 * W, 0.5 * body_h),
        )
    ]
    if isinstance(cover, CoverShape):
        battery += _cover_geoms(spec, cover)
    elif cover:
        Tc = np.eye(4)
        Tc[2, 3] = H - 0.5 * COVER_THICKNESS_M
        battery.append(_box("battery_cover", Tc, (0.5 * L, 0.5 * W, 0.5 * COVER_THICKNESS_M)))
    return table, battery


def _parts(parts: Iterable[PartGeom]) -> list[str]:
    out = []
    seen: set[str] = set()
    for part in parts:
        if part.name in seen:
            raise ValueError(f"parts: duplicate part name {part.name!r}")
        seen.add(part.name)
        p = np.asarray(part.p_world, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(
                f"parts[{part.name!r}].p_world must be 3 finite numbers, got {part.p_world}"
            )
        if not (part.radius_m > 0 and part.height_m > 0):
            raise ValueError(f"parts[{part.name!r}]: radius_m and height_m must be positive")
        c = p + np.array([0.0, 0.0, 0.5 * part.height_m])
        out.append(
            _geom(
                f"part/{part.name}",
                "cylinder",
                "part",
                pos=_f(c),
                size=_f((part.radius_m, 0.5 * part.height_m)),
            )
        )
    return out


def build_cell_mjcf(
    spec: CellSpec, parts: Iterable[PartGeom] | None = None, *, cover: bool | CoverShape = True
) -> str:
    """The cell as an MJCF document (metres, radians; see the module docstring for names).

    Args:
        spec: the cell.
        parts: optional plan parts as small cylinders (`PartGeom`), in `world`.
        cover: whether the pack's top cover is in place: True a flat box at the pack's height,
            a `CoverShape` its panel and flange, False none.
    """
    table, battery = _battery(spec, cover)
    g = spec.gantry
    T0 = g.origin.matrix()
    T_gb = spec.T_gantry_urbase()
    geoms: dict[str, str] = {}
    for shape in robot_shapes(spec):
        geoms[shape.body] = geoms.get(shape.body, "") + _shape_geom(shape)
    inertials = robot_inertials(spec)

    # Arm: nested link bodies; each hinge at the parent frame's origin about its z, in link coords.
    arm_xml = ""
    closers = ""
    for i, (row, jname) in enumerate(zip(spec.arm.dh, ARM_JOINT_NAMES, strict=True), start=1):
        F = _dh_matrix(row.d, row.a, row.alpha)
        F_inv = np.linalg.inv(F)
        anchor = F_inv[:3, 3]
        axis = F_inv[:3, :3] @ np.array([0.0, 0.0, 1.0])
        lo, hi = spec.arm.joint_lower[i - 1], spec.arm.joint_upper[i - 1]
        arm_xml += (
            f'<body name="link{i}" {_frame(F)}>'
            f'<joint name="{jname}" type="hinge" pos="{_f(anchor)}" axis="{_f(axis)}" '
            f'range="{lo:.12g} {hi:.12g}" limited="true"/>'
            f"{_inertial(inertials[f'link{i}'])}{geoms.get(f'link{i}', '')}"
        )
        closers += "</body>"
    T_tcp = spec.T_tool0_tcp()
    T_cam = spec.T_tool0_camera()
    tool_xml = (
        '<body name="tool0" pos="0 0 0" quat="1 0 0 0">'
        f"{_inertial(inertials['tool0'])}{geoms['tool0']}"
        f'<body name="tcp" {_frame(T_tcp)}><site name="tcp" size="0.005"/></body>'
        f'<body name="camera" {_frame(T_cam)}>{_inertial(inertials["camera"])}'
        '<site name="camera" size="0.005"/></body>'
        "</body>"
    )
    excludes = "".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in SELF_COLLISION_EXCLUDES)
    parts_xml = "".join(_parts(parts or ()))
    gantry_axis = g.axis.array()
    xml = (
        f'<mujoco model="{spec.name}">'
        '<compiler angle="radian" autolimits="true" inertiafromgeom="false"/>'
        '<option gravity="0 0 -9.81"/>'
        "<worldbody>"
        f"{_geom('floor', 'plane', 'env', size='5 5 0.1', pos='0 0 0')}"
        f'<body name="arch">{"".join(_arch(spec))}</body>'
        f'<body name="table">{"".join(table)}</body>'
        f'<body name="battery" {_frame(spec.T_world_battery())}>{"".join(battery)}</body>'
        f'<body name="parts">{parts_xml}</body>'
        f'<body name="gantry" {_frame(T0)}>'
        f'<joint name="{JOINT_NAMES[0]}" type="slide" axis="{_f(gantry_axis)}" '
        f'range="0 {g.travel_m:.12g}" limited="true"/>'
        f"{_inertial(inertials['gantry'])}{geoms['gantry']}"
        f'<body name="ur_base" {_frame(T_gb)}>{_inertial(inertials["ur_base"])}{geoms["ur_base"]}'
        f"{arm_xml}{tool_xml}{closers}"
        "</body></body>"
        "</worldbody>"
        f"<contact>{excludes}</contact>"
        "</mujoco>"
    )
    return xml
