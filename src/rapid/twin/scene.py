"""The twin's MuJoCo scene: the cell and robot from `rapid.cell.mjcf`, dressed, plus this pack.

`TwinScene(spec, world)` composes one `mujoco.MjModel`:

- the static cell and the robot from `rapid.cell.mjcf.build_cell_mjcf` (the same model the motion
  package checks collisions with; its `qpos[0:7]` is `q = [gantry_m, j1..j6]`), given materials;
- the pack at its TRUE pose (`GroundTruth.T_world_battery`, registration offset included): an
  aluminium tray, module tops inside, the dark glossy top cover (raised panel with beads and a
  warning label, perimeter flange), pads under parts that stand above the surface below them;
- every part of the world as a mocap body of coloured primitives (`rapid.twin.appearance`) and its
  seat (stud, hole) as static geoms;
- a light and a render camera (`render_cam`) that `rapid.twin.render.Renderer` places.

`sync()` copies the world's state into the MuJoCo data when `world.version` changed: joints,
part poses (a loose fastener rises; a held one rides in the socket), visibility (removed and
missing parts, a lifted cover). Hidden geoms move to group `HIDDEN_GROUP`, which no render shows.

Geom groups: 0 cell (floor, arch, table), 1 robot (carriage, arm, tool, camera), 2 pack, cover and
parts, 5 hidden. `owner_of_geom` maps each geom id to an owner index into `owners`: `""` (cell),
`"robot"`, `"pack"`, `"cover"`, `"part:<id>"`, `"seat:<id>"`; segmentation renders use it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.geometry import invert, matrix_to_quat, translation
from rapid.twin.appearance import FINISH_MATERIAL, Shape
from rapid.twin.cover import FLANGE_WIDTH_M, SHEET_M, CoverGeometry
from rapid.twin.gl import ensure_gl_backend
from rapid.twin.world import PRESENT_STATES, GroundTruth, World

ensure_gl_backend()
import mujoco  # noqa: E402  (after the GL backend is chosen)

__all__ = [
    "SceneOptions",
    "TwinScene",
    "CELL_GROUP",
    "ROBOT_GROUP",
    "PACK_GROUP",
    "HIDDEN_GROUP",
    "RENDER_CAMERA",
]

CELL_GROUP, ROBOT_GROUP, PACK_GROUP, HIDDEN_GROUP = 0, 1, 2, 5
RENDER_CAMERA = "render_cam"

_ROBOT_BODIES = (
    "gantry",
    "ur_base",
    "link1",
    "link2",
    "link3",
    "link4",
    "link5",
    "link6",
    "tool0",
    "tcp",
    "camera",
)

# (rgba, finish) of the cell's surfaces
_LOOK = {
    "floor": ((0.33, 0.33, 0.34, 1), "plastic"),
    "arch": ((0.72, 0.73, 0.75, 1), "steel"),
    "table": ((0.2, 0.24, 0.28, 1), "plastic"),
    "robot": ((0.76, 0.79, 0.82, 1), "plastic"),
    "robot_dark": ((0.12, 0.13, 0.15, 1), "plastic"),
    "tool": ((0.1, 0.1, 0.11, 1), "plastic"),
    "socket": ((0.6, 0.61, 0.64, 1), "steel"),
    "tray": ((0.66, 0.67, 0.69, 1), "steel"),
    "module": ((0.17, 0.2, 0.27, 1), "plastic"),
    "cover": ((0.045, 0.05, 0.055, 1), "dark"),
    "label": ((0.95, 0.78, 0.08, 1), "plastic"),
    "pad": ((0.06, 0.065, 0.07, 1), "dark"),
}


@dataclass(frozen=True)
class SceneOptions:
    """What to build. `robot`: include the gantry carriage, arm, tool and camera bodies (the render
    can still hide them by group); `offscreen_size`: the largest image any renderer of this scene
    will draw (width, height) [px]; `multisample`: MSAA samples for colour (0: off, fastest)."""

    robot: bool = True
    offscreen_size: tuple[int, int] = (1280, 960)
    multisample: int = 4


def _wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = matrix_to_quat(np.asarray(R)[:3, :3])
    return [w, x, y, z]


class TwinScene:
    """A MuJoCo model and data of the cell with one `World`'s pack; see the module docstring.

    Attributes: `model`, `data` (MuJoCo); `owners` (list of owner names), `owner_of_geom`
    ((ngeom,) int indices into `owners`); `world`; `spec`.
    """

    def __init__(self, spec: CellSpec, world: World, options: SceneOptions | None = None) -> None:
        self.spec = spec
        self.world = world
        self.options = options or SceneOptions()
        truth = world.ground_truth()
        self._materials: dict[tuple, str] = {}
        self._mjspec = self._base_spec()
        self._dress_cell()
        self._add_pack(truth)
        self._add_parts(truth)
        self._add_lights_and_camera()
        self.model = self._mjspec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        m.vis.map.znear = 0.01 / max(m.stat.extent, 1e-6)
        m.vis.map.zfar = 20.0 / max(m.stat.extent, 1e-6)
        self.camera_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, RENDER_CAMERA)
        self._index_geoms()
        self._synced_version: int | None = None
        self.lock = threading.RLock()
        """Held while the MuJoCo data is synced, rendered or ray-cast (threads share a scene)."""
        self.sync()

    # ---- construction -----------------------------------------------------------------------
    def _base_spec(self) -> mujoco.MjSpec:
        from rapid.cell.mjcf import build_cell_mjcf
        from rapid.plan.pack_cell import cell_for_pack

        # the table under this pack: sized from its outline (the placement is the cell's)
        cell = cell_for_pack(self.spec, self.world.pack)
        s = mujoco.MjSpec.from_string(build_cell_mjcf(cell, parts=None, cover=False))
        w, h = self.options.offscreen_size
        s.visual.global_.offwidth = int(w)
        s.visual.global_.offheight = int(h)
        s.visual.quality.offsamples = int(self.options.multisample)
        s.visual.headlight.ambient = [0.12, 0.12, 0.12]
        s.visual.headlight.diffuse = [0.35, 0.35, 0.35]
        s.visual.headlight.specular = [0.2, 0.2, 0.2]
        # the solid stand-in body of the collision model: the tray below replaces it
        body = s.geom("battery_body")
        if body is not None:
            s.delete(body)
        if not self.options.robot:
            gantry = s.body("gantry")
            if gantry is not None:
                s.delete(gantry)
        return s

    def _material(self, rgba, finish: str) -> str:
        key = (tuple(round(float(c), 3) for c in rgba), finish)
        name = self._materials.get(key)
        if name is None:
            name = f"mat{len(self._materials)}"
            spec_, shin = FINISH_MATERIAL[finish]
            self._mjspec.add_material(
                name=name, rgba=list(key[0]), specular=spec_, shininess=shin, reflectance=0.0
            )
            self._materials[key] = name
        return name

    def _look(self, name: str) -> str:
        rgba, finish = _LOOK[name]
        return self._material(rgba, finish)

    def _dress_cell(self) -> None:
        robot_bodies = set(_ROBOT_BODIES)
        for geom in self._mjspec.geoms:
            name = geom.name or ""
            body = geom.parent.name if geom.parent is not None else ""
            if body in robot_bodies:
                geom.group = ROBOT_GROUP
                if name.startswith(("tool_body", "tool_mount", "tool_flange")):
                    look = "tool"
                elif name.startswith(("tool_socket", "tool_extension")):
                    look = "socket"
                elif name.startswith(("camera", "base")):
                    look = "robot_dark"
                else:
                    look = "robot"
            elif name == "floor":
                look = "floor"
            elif name.startswith("arch"):
                look = "arch"
            elif name == "table":
                look = "table"
            else:
                look = "tray"
            geom.material = self._look(look)
            geom.rgba = [0.5, 0.5, 0.5, 1.0]  # MuJoCo's default: the material's colour shows

    def _visual(self, parent, name: str, kind: str, size, pos, quat, material: str, group: int):
        g = parent.add_geom()
        g.name = name
        g.contype = 0
        g.conaffinity = 0
        g.group = group
        g.material = material
        g.pos = [float(v) for v in pos]
        g.quat = [float(v) for v in quat]
        if kind == "box":
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = [float(v) for v in size]
        elif kind == "cylinder":
            g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            g.size = [float(size[0]), float(size[1]), 0.0]
        elif kind == "hex":
            g.type = mujoco.mjtGeom.mjGEOM_MESH
            g.meshname = self._hex_mesh(float(size[0]), float(size[1]))
        else:  # pragma: no cover - Shape.kind is a Literal
            raise ValueError(f"unknown shape kind {kind!r}")
        return g

    def _hex_mesh(self, half_af: float, half_h: float) -> str:
        name = f"hex_{half_af * 1e5:.0f}_{half_h * 1e5:.0f}"
        if self._mjspec.mesh(name) is None:
            r = half_af / math.cos(math.pi / 6)  # circumradius
            verts = []
            for z in (-half_h, half_h):
                for k in range(6):
                    a = math.pi / 6 + k * math.pi / 3  # flats face +-y, corners on +-x
                    verts += [r * math.cos(a), r * math.sin(a), z]
            self._mjspec.add_mesh(name=name, uservert=verts)
        return name

    def _shape(self, parent, name: str, shape: Shape, T_parent_frame: np.ndarray, group: int):
        T = T_parent_frame @ translation(*shape.pos)
        R = T[:3, :3] @ _rz(shape.yaw_rad)
        return self._visual(
            parent,
            name,
            shape.kind,
            shape.size,
            T[:3, 3],
            _wxyz(R),
            self._material(shape.rgba, shape.finish),
            group,
        )

    def _add_pack(self, truth: GroundTruth) -> None:
        s = self._mjspec
        battery = s.body("battery")
        T = truth.T_world_battery
        battery.pos = [float(v) for v in T[:3, 3]]
        battery.quat = _wxyz(T)
        g = truth.cover.geometry
        self._cover_geometry = g
        hx, hy = 0.5 * g.length_m, 0.5 * g.width_m
        fw = g.flange_width_m
        rim = FLANGE_WIDTH_M  # the tray's rim; the cover's flange may reach further in
        rim_top = g.flange_z - SHEET_M
        tray, module = self._look("tray"), self._look("module")
        ident = [1.0, 0.0, 0.0, 0.0]
        # tray floor up to the module tops, and the rim walls up to the flange
        self._visual(
            battery,
            "pack/floor",
            "box",
            (hx, hy, 0.5 * g.interior_z),
            (0, 0, 0.5 * g.interior_z),
            ident,
            module,
            PACK_GROUP,
        )
        wall_h = 0.5 * (rim_top - g.interior_z)
        zc = 0.5 * (rim_top + g.interior_z)
        for i, (px, py, sx, sy) in enumerate(
            (
                (0, hy - rim / 2, hx, rim / 2),
                (0, -hy + rim / 2, hx, rim / 2),
                (hx - rim / 2, 0, rim / 2, hy - rim),
                (-hx + rim / 2, 0, rim / 2, hy - rim),
            )
        ):
            self._visual(
                battery,
                f"pack/rim{i}",
                "box",
                (sx, sy, wall_h),
                (px, py, zc),
                ident,
                tray,
                PACK_GROUP,
            )
        # the cover: its own body so it can be lifted off as a whole
        cover = battery.add_body(name="cover")
        dark, label = self._material(g.rgba, g.finish), self._look("label")
        fz = g.flange_z - 0.5 * SHEET_M
        ox, oy = g.outer_half_extents
        ix, iy = hx - fw, hy - fw
        for i, (px, py, sx, sy) in enumerate(
            (
                (0, 0.5 * (oy + iy), ox, 0.5 * (oy - iy)),
                (0, -0.5 * (oy + iy), ox, 0.5 * (oy - iy)),
                (0.5 * (ox + ix), 0, 0.5 * (ox - ix), iy),
                (-0.5 * (ox + ix), 0, 0.5 * (ox - ix), iy),
            )
        ):
            self._visual(
                cover,
                f"cover/flange{i}",
                "box",
                (sx, sy, 0.5 * SHEET_M),
                (px, py, fz),
                ident,
                dark,
                PACK_GROUP,
            )
        pxh, pyh = g.panel_half_extents
        wall = 0.02
        base = g.flange_z - SHEET_M
        if not g.panels:
            h_panel = 0.5 * (g.top_z - base)
            self._visual(
                cover,
                "cover/panel",
                "box",
                (pxh + wall, pyh + wall, h_panel),
                (0, 0, g.top_z - h_panel),
                ident,
                dark,
                PACK_GROUP,
            )
        else:
            # the panels cut the main panel into cells, each of one height (a recess is a low cell)
            base = min([base] + [pn.top_z - SHEET_M for pn in g.panels])
            for k, (x0, x1, y0, y1, z) in enumerate(_panel_cells(g, pxh + wall, pyh + wall)):
                half = 0.5 * (z - base)
                if half <= 0:
                    continue
                self._visual(
                    cover,
                    f"cover/panel{k}",
                    "box",
                    (0.5 * (x1 - x0), 0.5 * (y1 - y0), half),
                    (0.5 * (x0 + x1), 0.5 * (y0 + y1), z - half),
                    ident,
                    dark,
                    PACK_GROUP,
                )
        # stiffening beads along the length, interrupted where a part sits (it sits on the
        # panel, not on a bead) or a panel of another height is, and a warning label near one end
        T_bw = invert(truth.T_world_battery)
        spots = [
            ((T_bw @ p.T_world_seat)[:3, 3], p.appearance.radius_m + 0.006)
            for p in truth.parts.values()
            if not p.under_cover
        ]
        half_x, half_w = 0.8 * pxh, 0.05 * pyh
        for k, y in enumerate(np.linspace(-0.55, 0.55, 4) * pyh if g.beads else ()):
            cuts = sorted((p[0] - r, p[0] + r) for p, r in spots if abs(p[1] - y) < half_w + r)
            cuts = sorted(
                cuts
                + [
                    (pn.x_min - 0.01, pn.x_max + 0.01)
                    for pn in g.panels
                    if pn.y_min - 0.01 < y + half_w and y - half_w < pn.y_max + 0.01
                ]
            )
            start, pieces = -half_x, []
            for a, b in cuts:
                if a > start:
                    pieces.append((start, min(a, half_x)))
                start = max(start, b)
            if start < half_x:
                pieces.append((start, half_x))
            for j, (a, b) in enumerate(p for p in pieces if p[1] - p[0] > 0.005):
                self._visual(
                    cover,
                    f"cover/bead{k}_{j}",
                    "box",
                    (0.5 * (b - a), half_w, 0.001),
                    (0.5 * (a + b), y, g.top_z + 0.001),
                    ident,
                    dark,
                    PACK_GROUP,
                )
        if g.warning_label:
            lx, ly = 0.6 * pxh, 0.8 * pyh
            lz = g.surface_z(lx, ly) or g.top_z
            self._visual(
                cover,
                "cover/label",
                "box",
                (0.05, 0.035, 0.0002),
                (lx, ly, lz + 0.0002),
                ident,
                label,
                PACK_GROUP,
            )

    def _surface_below(self, g: CoverGeometry, p_battery: np.ndarray, under: bool) -> float:
        if under:
            return g.interior_z
        z = g.surface_z(float(p_battery[0]), float(p_battery[1]))
        return 0.0 if z is None else z

    def _add_parts(self, truth: GroundTruth) -> None:
        s = self._mjspec
        g = truth.cover.geometry
        T_battery_world = invert(truth.T_world_battery)
        battery, cover = s.body("battery"), s.body("cover")
        pad = self._look("pad")
        self._part_bodies: dict[str, str] = {}
        self._on_cover: set[str] = set()
        for pid, part in truth.parts.items():
            look = part.appearance
            body = s.worldbody.add_body(name=f"twin_part/{pid}", mocap=True)
            body.pos = [float(v) for v in part.T_world_part[:3, 3]]
            body.quat = _wxyz(part.T_world_part)
            for k, shape in enumerate(look.body):
                self._shape(body, f"part/{pid}/{k}", shape, np.eye(4), PACK_GROUP)
            self._part_bodies[pid] = body.name
            # the seat belongs to the pack (or to the cover, for parts on the cover)
            T_b_seat = T_battery_world @ part.T_world_seat
            p = T_b_seat[:3, 3]
            on_cover = not part.under_cover and g.surface_z(float(p[0]), float(p[1])) is not None
            host = cover if on_cover else battery
            if on_cover:
                self._on_cover.add(pid)
            for k, shape in enumerate(look.seat):
                self._shape(host, f"seat/{pid}/{k}", shape, T_b_seat, PACK_GROUP)
            z_bottom = p[2] - look.height_m
            z_surface = self._surface_below(g, p, part.under_cover)
            # stands above what is below it: a boss/bracket (parts without a radius, such as a
            # cover lying on the pack, get none: MuJoCo refuses a zero-size cylinder)
            if z_bottom - z_surface > 0.001 and look.radius_m > 0:
                half = 0.5 * (z_bottom - z_surface)
                self._visual(
                    host,
                    f"seat/{pid}/pad",
                    "cylinder",
                    (1.6 * look.radius_m, half, 0),
                    (p[0], p[1], z_surface + half),
                    [1, 0, 0, 0],
                    pad,
                    PACK_GROUP,
                )

    def _add_lights_and_camera(self) -> None:
        s = self._mjspec
        T_wb = self.spec.T_world_battery()
        light = s.worldbody.add_light(name="ceiling")
        light.pos = [float(T_wb[0, 3]), float(T_wb[1, 3]) + 0.5, 3.2]
        light.dir = [0.0, -0.15, -1.0]
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.castshadow = False
        light.diffuse = [0.45, 0.45, 0.45]
        light.specular = [0.25, 0.25, 0.25]
        light.ambient = [0.05, 0.05, 0.05]
        cam = s.worldbody.add_camera(name=RENDER_CAMERA)
        intr = self.spec.camera.intrinsics
        cam.resolution = [intr.width, intr.height]
        cam.sensor_size = [intr.width * 1e-5, intr.height * 1e-5]
        cam.focal_pixel = [intr.fx, intr.fy]
        cam.principal_pixel = [0.0, 0.0]

    def _index_geoms(self) -> None:
        m = self.model
        owners = ["", "robot", "pack", "cover"]
        index = {name: i for i, name in enumerate(owners)}
        owner = np.zeros(m.ngeom, dtype=np.int32)
        self._geoms_of: dict[str, list[int]] = {}
        robot_bodies = {
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in _ROBOT_BODIES
        } - {-1}
        cover_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "cover")
        for gid in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, gid) or ""
            body = int(m.geom_bodyid[gid])
            if name.startswith(("part/", "seat/")):
                kind, pid = name.split("/")[:2]
                key = f"{kind}:{pid}"
            elif body in robot_bodies:
                key = "robot"
            elif body == cover_body:
                key = "cover"
            elif name.startswith("pack/"):
                key = "pack"
            else:
                key = ""
            if key not in index:
                index[key] = len(owners)
                owners.append(key)
            owner[gid] = index[key]
            self._geoms_of.setdefault(key, []).append(gid)
        self.owners = owners
        self.owner_of_geom = owner
        self._owner_index = index
        self._base_group = m.geom_group.copy()
        self._mocap_of = {
            pid: int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)])
            for pid, b in self._part_bodies.items()
        }

    # ---- state ----------------------------------------------------------------------------------
    def owner_index(self, owner: str) -> int:
        """Index of an owner name (`"cover"`, `"part:<id>"`, ...) in `owners`; -1 if absent."""
        return self._owner_index.get(owner, -1)

    def _show(self, key: str, visible: bool) -> None:
        for gid in self._geoms_of.get(key, ()):
            self.model.geom_group[gid] = self._base_group[gid] if visible else HIDDEN_GROUP

    def sync(self, force: bool = False) -> GroundTruth:
        """Bring the MuJoCo state up to the world's (no-op when `world.version` is unchanged);
        returns the ground truth it synced to."""
        with self.lock:
            return self._sync(force)

    def _sync(self, force: bool) -> GroundTruth:
        truth = self.world.ground_truth()
        if not force and truth.version == self._synced_version:
            return truth
        d = self.data
        if self.options.robot:
            d.qpos[:7] = truth.q
        held = truth.tool.held_part
        T_world_tcp = None
        if held is not None:
            T_world_tcp = truth.T_world_tcp()
        for pid, part in truth.parts.items():
            mocap = self._mocap_of[pid]
            T = part.T_world_part
            visible = part.state in PRESENT_STATES
            if pid == held and T_world_tcp is not None:
                h = part.appearance.height_m
                T = T_world_tcp @ translation(0, 0, -h) @ _flip_x()
                visible = True
            d.mocap_pos[mocap] = T[:3, 3]
            d.mocap_quat[mocap] = _wxyz(T)
            self._show(f"part:{pid}", visible)
        self._show("cover", truth.cover.in_place)
        for pid in self._on_cover:
            # seats on the cover go with it, and so does whatever is still fastened to it
            self._show(f"seat:{pid}", truth.cover.in_place)
            if not truth.cover.in_place and pid != held:
                self._show(f"part:{pid}", False)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        self._synced_version = truth.version
        return truth

    def ray_pack(self, p_world: np.ndarray, direction_world: np.ndarray) -> float | None:
        """Distance [m] along a ray to the first visible surface of the pack, cover or parts
        (group 2; the cell and the robot are ignored), None when it hits nothing."""
        with self.lock:
            self.sync()
            d = np.asarray(direction_world, dtype=float)
            d = d / np.linalg.norm(d)
            groups = np.zeros(6, dtype=np.uint8)
            groups[PACK_GROUP] = 1
            geomid = np.zeros(1, dtype=np.int32)
            dist = mujoco.mj_ray(
                self.model,
                self.data,
                np.asarray(p_world, dtype=float),
                d,
                groups,
                1,
                -1,
                geomid,
            )
            return None if dist < 0 else float(dist)


def _panel_cells(g: CoverGeometry, hx: float, hy: float) -> list[tuple[float, ...]]:
    """The main panel's footprint (|x| <= hx, |y| <= hy) cut at every panel edge: (x0, x1, y0,
    y1, top z) per cell, the height `g.surface_z` at its centre [m]."""
    xs, ys = {-hx, hx}, {-hy, hy}
    for p in g.panels:
        xs |= {min(max(v, -hx), hx) for v in (p.x_min, p.x_max)}
        ys |= {min(max(v, -hy), hy) for v in (p.y_min, p.y_max)}
    xs_, ys_ = sorted(xs), sorted(ys)
    cells = []
    for x0, x1 in zip(xs_[:-1], xs_[1:], strict=True):
        for y0, y1 in zip(ys_[:-1], ys_[1:], strict=True):
            if x1 - x0 > 1e-6 and y1 - y0 > 1e-6:
                z = g.surface_z(0.5 * (x0 + x1), 0.5 * (y0 + y1))
                cells.append((x0, x1, y0, y1, g.top_z if z is None else z))
    return cells


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _flip_x() -> np.ndarray:
    return np.diag([1.0, -1.0, -1.0, 1.0])
