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

Collision primitive sizes (UR16e, radii in m; chosen to enclose the outline with a few mm to spare):
base 0.080 (a flat box 0.16 x 0.16 x 0.06 under the mount, and the riser to the plate), shoulder
housings 0.075 (`link1_pan` along joint 1, `link1_shoulder` along joint 2 out to the upper arm),
upper-arm tube 0.050 offset 0.176 laterally, forearm tube 0.050 offset 0.040, wrist housings 0.045
(wrist 1 out to `d4`), flange and mount 0.045. Lateral offsets are along the joint axes from the DH
link plane (the UR10e-family layout: upper arm outboard, forearm inboard, wrist 1 back out to
`d4`). Tool (the nut-runner, socket along tool0 x): the mount up to the socket axis at
`spec.tool.flange_to_axis_m`, a right-angle head (capsule, radius 0.040) from 0.02 m behind tool0's
z axis to `head_length_m`, the extension (0.012) and the socket (0.016), whose rounded end reaches
the TCP exactly. Camera: the D435i's 90 x 25 x 25 mm body behind its optical frame, on a 30 x 10 mm
bracket from the mount. Gantry: plate `plate_size_m`, a carriage block above it, riser to the UR
base. Arch: rail beam 0.2 m wide above the carriage up to `arch_height_m`, cross beams and legs
(0.12 m square) outside the travel and `arch_width_m` apart. Table: the pack's footprint + 0.10 m
each side, a solid block up to `table_height_m`. Pack: `battery.size_m`, the top 12 mm the cover.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.cell.urdf import ARM_JOINT_NAMES, JOINT_NAMES
from rapid.geometry import matrix_to_quat

__all__ = [
    "PartGeom",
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

LINK_RADII_M: dict[str, float] = {
    "base": 0.080,
    "shoulder": 0.075,
    "upper_arm": 0.050,
    "forearm": 0.050,
    "wrist": 0.045,
    "flange": 0.045,
}
"""Capsule radii of the UR16e collision model [m] (see the module docstring)."""

UPPER_ARM_OFFSET_M = 0.176
"""Lateral offset of the upper-arm tube along joint 2/3's axis from the DH link plane [m]."""
FOREARM_OFFSET_M = 0.040
"""Lateral offset of the forearm tube along joint 3/4's axis [m]."""

TABLE_MARGIN_M = 0.10
"""The table's top extends this far beyond the pack's footprint on every side [m]."""
COVER_THICKNESS_M = 0.012
"""The top cover's thickness; it forms the top of the pack's outline `spec.battery.size_m` [m]."""

# Arch: rail beam cross-section, leg and cross-beam sections [m].
_RAIL_HALF_WIDTH, _RAIL_GAP = 0.10, 0.005
_LEG_HALF, _BEAM_HALF = 0.06, 0.06
_CARRIAGE_HEIGHT = 0.06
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


def _frame_along(p0: np.ndarray, p1: np.ndarray, up: np.ndarray) -> np.ndarray:
    """A frame at the midpoint of p0-p1 with x along it and z as close to `up` as possible."""
    x = (p1 - p0) / np.linalg.norm(p1 - p0)
    z = up - np.dot(up, x) * x
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = 0.5 * (p0 + p1)
    return T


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
    rail_bottom = plate_top + _CARRIAGE_HEIGHT + _RAIL_GAP
    top = g.arch_height_m
    z_mid = 0.5 * (rail_bottom + top)
    p_start = T0[:3, 3] - margin * axis_w
    p_end = T0[:3, 3] + (g.travel_m + margin) * axis_w
    out = []
    a, b = p_start.copy(), p_end.copy()
    a[2] = b[2] = z_mid
    T = _frame_along(a, b, up)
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
        T = _frame_along(c0, c1, up)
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


def _battery(spec: CellSpec, cover: bool) -> tuple[list[str], list[str]]:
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
    if cover:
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


def _tz(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T


def _dh_matrix(d: float, a: float, alpha: float) -> np.ndarray:
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, d], [0, 0, 0, 1.0]])


def _link_geoms(spec: CellSpec) -> dict[str, list[str]]:
    """Collision capsules per link body, in that body's DH frame."""
    r = LINK_RADII_M
    d1, a2, a3, d4, d5, d6 = (
        spec.arm.dh[0].d,
        spec.arm.dh[1].a,
        spec.arm.dh[2].a,
        spec.arm.dh[3].d,
        spec.arm.dh[4].d,
        spec.arm.dh[5].d,
    )
    s, f = UPPER_ARM_OFFSET_M, FOREARM_OFFSET_M
    return {
        # link1: y1 is joint 1's axis (towards the base is -y1), z1 joint 2's axis.
        "link1": [
            _capsule("link1_pan", (0, -0.6 * d1, 0), (0, 0, 0), r["shoulder"]),
            _capsule("link1_shoulder", (0, 0, 0), (0, 0, s), r["shoulder"]),
        ],
        # link2: the elbow (joint 3) at the origin, the shoulder at (-a2, 0, 0).
        "link2": [
            _capsule("link2_upper_arm", (-a2, 0, s), (0, 0, s), r["upper_arm"]),
            _capsule("link2_elbow", (0, 0, f), (0, 0, s), r["upper_arm"]),
        ],
        # link3: wrist 1 (joint 4) at the origin, the elbow at (-a3, 0, 0).
        "link3": [
            _capsule("link3_forearm", (-a3, 0, f), (0, 0, f), r["forearm"]),
            _capsule("link3_wrist1", (0, 0, f), (0, 0, d4), r["wrist"]),
        ],
        # link4: z4 is joint 5's axis; link5's origin at (0, 0, d5).
        "link4": [_capsule("link4_wrist2", (0, 0, -0.5 * r["wrist"]), (0, 0, d5), r["wrist"])],
        # link5: z5 is joint 6's axis; the flange at (0, 0, d6).
        "link5": [_capsule("link5_wrist3", (0, 0, 0), (0, 0, d6 - 0.5 * r["wrist"]), r["wrist"])],
    }


def _tool_geoms(spec: CellSpec) -> list[str]:
    """Nut-runner and camera on tool0 (frame: the flange, z out of it; socket along tool0 x)."""
    t = spec.tool
    zc = t.flange_to_axis_m
    ext0 = t.head_length_m
    ext1 = ext0 + t.extension_length_m
    tip = t.reach_m
    r_mount, r_ext, r_sock = LINK_RADII_M["flange"], 0.012, 0.016
    out = [
        # flange and mount up to the head, one capsule along tool0 z
        _capsule("tool_mount", (0, 0, r_mount - 0.024), (0, 0, zc - 0.04), r_mount),
        _capsule("tool_body", (-0.02, 0, zc), (ext0 - 0.04, 0, zc), 0.040),
        _capsule("tool_extension", (ext0 - 0.04, 0, zc), (ext1 - r_ext, 0, zc), r_ext),
        # the socket's rounded end reaches the tip exactly
        _capsule("tool_socket", (ext1, 0, zc), (tip - r_sock, 0, zc), r_sock),
    ]
    T_cam = spec.T_tool0_camera()
    # Camera body: 90 (x) x 25 (y) x 25 (z) mm, the optical frame on its front face.
    T_body = T_cam.copy()
    T_body[:3, 3] = T_cam[:3, 3] - 0.0125 * T_cam[:3, 2]
    out.append(_box("camera_body", T_body, (0.045, 0.0125, 0.0125), group="robot"))
    # Bracket: from the mount towards the camera, a flat bar in the tool0 x-y plane.
    p_cam = T_body[:3, 3]
    p0 = np.array([0.0, 0.0, min(zc, p_cam[2])])
    if np.linalg.norm(p_cam[:2]) > 1e-6:
        T_br = _frame_along(p0, np.array([p_cam[0], p_cam[1], p0[2]]), np.array([0.0, 0.0, 1.0]))
        out.append(
            _box(
                "camera_bracket",
                T_br,
                (0.5 * np.linalg.norm(p_cam[:2]), 0.015, 0.005),
                group="robot",
            )
        )
    return out


def build_cell_mjcf(
    spec: CellSpec, parts: Iterable[PartGeom] | None = None, *, cover: bool = True
) -> str:
    """The cell as an MJCF document (metres, radians; see the module docstring for names).

    Args:
        spec: the cell.
        parts: optional plan parts as small cylinders (`PartGeom`), in `world`.
        cover: whether the pack's top cover is in place.
    """
    table, battery = _battery(spec, cover)
    g = spec.gantry
    T0 = g.origin.matrix()
    px, py, pz = g.plate_size_m
    plate = np.eye(4)
    plate[2, 3] = 0.5 * pz
    carriage = np.eye(4)
    carriage[2, 3] = pz + 0.5 * _CARRIAGE_HEIGHT
    T_gb = spec.T_gantry_urbase()
    riser_len = float(np.linalg.norm(T_gb[:3, 3]))
    r_base = LINK_RADII_M["base"]
    gantry_geoms = [
        _box("gantry_plate", plate, (0.5 * px, 0.5 * py, 0.5 * pz), group="robot"),
        _box(
            "gantry_carriage",
            carriage,
            (0.5 * px * 0.8, 0.5 * py * 0.8, 0.5 * _CARRIAGE_HEIGHT),
            group="robot",
        ),
    ]
    if riser_len > 1e-6:
        gantry_geoms.append(
            _capsule(
                "gantry_riser",
                T_gb[:3, 3] * (r_base / riser_len),
                T_gb[:3, 3] * (1.0 - r_base / riser_len),
                r_base,
            )
        )
    # The base housing, a disc under the mount: a flat box (box-capsule pairs are analytic).
    base_geom = _box("base", _tz(0.03), (r_base, r_base, 0.03), group="robot")
    link_geoms = _link_geoms(spec)
    masses = (7.369, 10.45, 4.321, 2.18, 2.033, 0.907)  # UR16e link masses [kg] (URDF)

    # Arm: nested link bodies; each hinge at the parent frame's origin about its z, in link coords.
    arm_xml = ""
    closers = ""
    for i, (row, jname) in enumerate(zip(spec.arm.dh, ARM_JOINT_NAMES, strict=True), start=1):
        F = _dh_matrix(row.d, row.a, row.alpha)
        F_inv = np.linalg.inv(F)
        anchor = F_inv[:3, 3]
        axis = F_inv[:3, :3] @ np.array([0.0, 0.0, 1.0])
        lo, hi = spec.arm.joint_lower[i - 1], spec.arm.joint_upper[i - 1]
        geoms = "".join(link_geoms.get(f"link{i}", []))
        arm_xml += (
            f'<body name="link{i}" {_frame(F)}>'
            f'<joint name="{jname}" type="hinge" pos="{_f(anchor)}" axis="{_f(axis)}" '
            f'range="{lo:.12g} {hi:.12g}" limited="true"/>'
            f'<inertial pos="0 0 0" mass="{masses[i - 1]}" diaginertia="0.02 0.02 0.02"/>'
            f"{geoms}"
        )
        closers += "</body>"
    T_tcp = spec.T_tool0_tcp()
    T_cam = spec.T_tool0_camera()
    tool_xml = (
        '<body name="tool0" pos="0 0 0" quat="1 0 0 0">'
        f'<inertial pos="0 0 {spec.tool.flange_to_axis_m}" mass="{spec.tool.mass_kg}" diaginertia="0.01 0.01 0.01"/>'
        f"{''.join(_tool_geoms(spec))}"
        f'<body name="tcp" {_frame(T_tcp)}><site name="tcp" size="0.005"/></body>'
        f'<body name="camera" {_frame(T_cam)}><site name="camera" size="0.005"/></body>'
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
        '<inertial pos="0 0 0.05" mass="30" diaginertia="1 1 1"/>'
        f"{''.join(gantry_geoms)}"
        f'<body name="ur_base" {_frame(T_gb)}>{base_geom}'
        f"{arm_xml}{tool_xml}{closers}"
        "</body></body>"
        "</worldbody>"
        f"<contact>{excludes}</contact>"
        "</mujoco>"
    )
    return xml
