"""`CellSpec`: the single description of the cell (DESIGN.md, principle 1).

Everything that needs a dimension, a limit or a mounting transform reads it from here: kinematics,
the collision model, the URDF, the twin's scene. Frames (DESIGN.md):

- `world`: on the floor under the gantry rail's zero end; x along the rail, z up.
- `gantry`: the carriage plate's underside; `T_world_gantry(q0) = origin * Trans(axis * q0)`.
- `ur_base`: the UR16e DH base frame, hanging under the plate (its z, joint 1's axis, points down).
- `tool0`: the UR flange (DH frame 6).
- `tcp`: the nut-runner socket tip; its z axis is the approach direction (into the fastener).
- `camera`: the colour optical frame (z forward, x right, y down).
- `battery`: the pack's frame: centre of its footprint on the table, x along its length, z up.

Units are SI (m, rad, s, N).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from rapid.geometry import Pose, Quaternion, Vec3, matrix_to_quat, rot_x, rot_y, translation

__all__ = [
    "DHRow",
    "ArmSpec",
    "GantrySpec",
    "ToolSpec",
    "CameraIntrinsics",
    "CameraSpec",
    "BatterySpec",
    "WorkspaceEnvelope",
    "SafetySpec",
    "Endpoint",
    "DevicesSpec",
    "CellSpec",
    "EXTENSION_LENGTHS_M",
]

_TAU = 2.0 * math.pi
EXTENSION_LENGTHS_M: dict[str, float] = {"6in": 6 * 0.0254, "2.5in": 2.5 * 0.0254}


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _pose(T: np.ndarray) -> Pose:
    return Pose(
        position=Vec3.of(T[:3, 3]),
        orientation=Quaternion.of(matrix_to_quat(T[:3, :3])),
    )


class DHRow(_Spec):
    """One row of the standard Denavit–Hartenberg table: T = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""

    d: float = Field(allow_inf_nan=False, description="offset along the previous z [m]")
    a: float = Field(allow_inf_nan=False, description="length along the new x [m]")
    alpha: float = Field(allow_inf_nan=False, description="twist about the new x [rad]")


# Universal Robots' published UR16e table (same as ros-industrial's default_kinematics.yaml).
_UR16E_DH = (
    DHRow(d=0.1807, a=0.0, alpha=math.pi / 2),
    DHRow(d=0.0, a=-0.4784, alpha=0.0),
    DHRow(d=0.0, a=-0.36, alpha=0.0),
    DHRow(d=0.17415, a=0.0, alpha=math.pi / 2),
    DHRow(d=0.11985, a=0.0, alpha=-math.pi / 2),
    DHRow(d=0.11655, a=0.0, alpha=0.0),
)


class ArmSpec(_Spec):
    """The 6-DoF arm (UR16e by default). Angles in rad, speeds in rad/s, accelerations in rad/s^2."""

    model: str = "UR16e"
    dh: tuple[DHRow, DHRow, DHRow, DHRow, DHRow, DHRow] = _UR16E_DH
    # UR: +/-360 deg on every joint; the elbow is limited to +/-180 deg as in the ROS description,
    # since the forearm hits the upper arm beyond that.
    joint_lower: tuple[float, ...] = (-_TAU, -_TAU, -math.pi, -_TAU, -_TAU, -_TAU)
    joint_upper: tuple[float, ...] = (_TAU, _TAU, math.pi, _TAU, _TAU, _TAU)
    max_speed: tuple[float, ...] = tuple(math.radians(v) for v in (120, 120, 180, 180, 180, 180))
    # Not published by UR; chosen conservatively above URScript's movej default (1.4 rad/s^2).
    max_accel: tuple[float, ...] = (2.0, 2.0, 3.0, 3.0, 3.0, 3.0)
    max_torque_nm: tuple[float, ...] = (330.0, 330.0, 150.0, 54.0, 54.0, 54.0)
    payload_kg: float = Field(16.0, gt=0)
    reach_m: float = Field(0.9, gt=0)

    @model_validator(mode="after")
    def _check(self) -> ArmSpec:
        for name in ("joint_lower", "joint_upper", "max_speed", "max_accel", "max_torque_nm"):
            values = getattr(self, name)
            if len(values) != 6:
                raise ValueError(f"{name} needs 6 values (one per arm joint), got {len(values)}")
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be finite, got {values}")
        for i, (lo, hi) in enumerate(zip(self.joint_lower, self.joint_upper, strict=True)):
            if not lo < hi:
                raise ValueError(f"joint {i + 1}: lower limit {lo} must be below upper {hi}")
        for name in ("max_speed", "max_accel", "max_torque_nm"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        return self

    def dh_array(self) -> np.ndarray:
        """(6, 3) array of (d, a, alpha)."""
        return np.array([(r.d, r.a, r.alpha) for r in self.dh])


class GantrySpec(_Spec):
    """The linear axis (joint 0) and the arch that carries it."""

    axis: Vec3 = Vec3(x=1.0, y=0.0, z=0.0)
    travel_m: float = Field(2.1, gt=0, description="usable travel [m]; q0 in [0, travel_m]")
    origin: Pose = Field(
        default=Pose.from_xyz(0.0, 0.0, 2.0),
        description="T_world_gantry at q0 = 0: the plate's underside at the rail's zero end",
    )
    base_mount: Pose = Field(
        default_factory=lambda: _pose(translation(0.0, 0.0, -0.25) @ rot_x(math.pi)),
        description="T_gantry_urbase: the UR base hangs 0.25 m under the plate on a riser, upside down",
    )
    max_speed_m_s: float = Field(1.0, gt=0)
    max_accel_m_s2: float = Field(1.0, gt=0)
    arch_height_m: float = Field(2.5, gt=0)
    arch_width_m: float = Field(2.4, gt=0, description="clear width between the arch's legs [m]")
    plate_size_m: tuple[float, float, float] = (0.45, 0.45, 0.03)
    encoder_resolution_m: float = Field(1e-3, gt=0, description="absolute encoder step (1 mm)")

    @model_validator(mode="after")
    def _check(self) -> GantrySpec:
        n = math.sqrt(self.axis.x**2 + self.axis.y**2 + self.axis.z**2)
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"axis must be a unit vector, |axis| = {n:.6g}")
        return self


class ToolSpec(_Spec):
    """The nut-runner. Its torque axis is perpendicular to the last joint (so the 54 Nm wrist joints
    need not react fastener torque): the socket points along tool0's x axis."""

    name: str = "nut-runner"
    extension: Literal["6in", "2.5in"] = "6in"
    flange_to_axis_m: float = Field(
        0.075, gt=0, description="from the flange along tool0 z to the socket axis [m]"
    )
    head_length_m: float = Field(
        0.10, gt=0, description="from tool0's z axis to the drive end along the socket axis [m]"
    )
    socket_length_m: float = Field(0.045, gt=0, description="socket, drive to tip [m]")
    mass_kg: float = Field(2.8, gt=0)
    max_rpm: float = Field(800.0, gt=0)

    @property
    def extension_length_m(self) -> float:
        return EXTENSION_LENGTHS_M[self.extension]

    @property
    def reach_m(self) -> float:
        """Distance from tool0's z axis to the socket tip along the socket axis [m]."""
        return self.head_length_m + self.extension_length_m + self.socket_length_m

    def T_tool0_tcp(self) -> np.ndarray:
        """tool0 -> tcp. tcp z (approach) = tool0 x; tcp origin at the socket tip."""
        return (
            translation(0.0, 0.0, self.flange_to_axis_m)
            @ rot_y(math.pi / 2)
            @ translation(0.0, 0.0, self.reach_m)
        )


class CameraIntrinsics(_Spec):
    """Pinhole intrinsics of the colour stream (depth is aligned to it), D435-like at 640x480."""

    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fx: float = Field(615.0, gt=0)
    fy: float = Field(615.0, gt=0)
    cx: float = 320.0
    cy: float = 240.0
    depth_min_m: float = Field(0.28, gt=0)
    depth_max_m: float = Field(3.0, gt=0)

    def matrix(self) -> np.ndarray:
        """3x3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def fov_y_rad(self) -> float:
        return 2.0 * math.atan(self.height / (2.0 * self.fy))


class CameraSpec(_Spec):
    """The wrist RGB-D camera, on the tool mount, tilted away so the nut-runner stays out of view."""

    model: str = "Intel RealSense D435i"
    mount: Pose = Field(
        default_factory=lambda: _pose(
            translation(0.03, -0.13, 0.075) @ rot_y(math.pi / 2) @ rot_x(math.radians(12.0))
        ),
        description="T_tool0_camera (colour optical frame), looking along the socket direction",
    )
    intrinsics: CameraIntrinsics = CameraIntrinsics()


class BatterySpec(_Spec):
    """The pack and its placement on the table."""

    model: str = "hyundai_ioniq5"
    size_m: tuple[float, float, float] = (2.12, 1.22, 0.16)
    mass_kg: float = Field(450.0, gt=0)
    voltage_v: float = Field(800.0, gt=0)
    placement: Pose = Field(
        default=Pose.from_xyz(1.05, 0.0, 0.70),
        description="T_world_battery: footprint centre on a 0.70 m table, centred in the travel",
    )
    table_height_m: float = Field(0.70, gt=0)

    @model_validator(mode="after")
    def _check(self) -> BatterySpec:
        if any(v <= 0 for v in self.size_m):
            raise ValueError(f"size_m must be positive, got {self.size_m}")
        return self


class WorkspaceEnvelope(_Spec):
    """An axis-aligned box in `world` that every TCP target must lie in [m]."""

    min: Vec3 = Vec3(x=-0.30, y=-0.95, z=0.72)
    max: Vec3 = Vec3(x=2.40, y=0.95, z=1.65)

    @model_validator(mode="after")
    def _check(self) -> WorkspaceEnvelope:
        lo, hi = self.min.array(), self.max.array()
        if not np.all(lo < hi):
            raise ValueError(f"min {lo.tolist()} must be below max {hi.tolist()} on every axis")
        return self

    def contains(self, p_world: np.ndarray, margin_m: float = 0.0) -> np.ndarray | bool:
        """Whether point(s) `(..., 3)` lie inside (shrunk by `margin_m`)."""
        p = np.asarray(p_world, dtype=float)
        inside = np.all(
            (p >= self.min.array() + margin_m) & (p <= self.max.array() - margin_m), axis=-1
        )
        return bool(inside) if inside.ndim == 0 else inside

    def violation(self, p_world: np.ndarray) -> str | None:
        """None when inside, else a message naming the axis, the value and the bound."""
        p = np.asarray(p_world, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            return f"target {p.tolist()} is not finite"
        for i, axis in enumerate("xyz"):
            lo, hi = self.min.array()[i], self.max.array()[i]
            if not lo <= p[i] <= hi:
                return (
                    f"target {axis} = {p[i]:.4f} m is outside the workspace envelope "
                    f"[{lo:.3f}, {hi:.3f}] m"
                )
        return None


class SafetySpec(_Spec):
    """Collaborative limits applied on top of the hardware limits."""

    speed_scale: float = Field(1.0, gt=0, le=1.0, description="fraction of max joint speeds")
    accel_scale: float = Field(1.0, gt=0, le=1.0, description="fraction of max accelerations")
    max_tcp_speed_m_s: float = Field(1.0, gt=0, description="ISO/TS 15066-style TCP speed cap")
    contact_force_n: float = Field(10.0, gt=0, description="down-force while unscrewing [N]")
    max_force_n: float = Field(60.0, gt=0, description="force above which motion is aborted [N]")
    min_wrist_plate_clearance_m: float = Field(
        0.65,
        gt=0,
        description=(
            "least Euclidean distance from the wrist centre (joints 5 and 6 meet) to the centre of "
            "the plate's underside, as in the research cell's IK filter [m]"
        ),
    )


class Endpoint(_Spec):
    host: str = "127.0.0.1"
    port: int = Field(ge=0, le=65535)


class DevicesSpec(_Spec):
    """Where the devices are: `sim` uses the twin's simulators on loopback, `real` the hardware."""

    mode: Literal["sim", "real"] = "sim"
    gantry: Endpoint = Endpoint(port=5020)
    nutrunner: Endpoint = Endpoint(port=5030)
    nutrunner_udp_port: int = Field(5031, ge=0, le=65535)
    arm_host: str = "127.0.0.1"
    camera_serial: str = ""
    timeout_s: float = Field(2.0, gt=0)


class CellSpec(_Spec):
    """The whole cell. `CellSpec()` is the research cell; `CellSpec.load("cell.toml")` another."""

    name: str = "rapid-research-cell"
    arm: ArmSpec = ArmSpec()
    gantry: GantrySpec = GantrySpec()
    tool: ToolSpec = ToolSpec()
    camera: CameraSpec = CameraSpec()
    battery: BatterySpec = BatterySpec()
    workspace: WorkspaceEnvelope = WorkspaceEnvelope()
    safety: SafetySpec = SafetySpec()
    devices: DevicesSpec = DevicesSpec()

    # ---- joint vector q = [gantry_m, j1..j6] -------------------------------------------------
    @property
    def dof(self) -> int:
        return 7

    @property
    def q_lower(self) -> np.ndarray:
        """(7,) lower joint limits: [m, rad x 6]."""
        return np.array([0.0, *self.arm.joint_lower])

    @property
    def q_upper(self) -> np.ndarray:
        """(7,) upper joint limits: [m, rad x 6]."""
        return np.array([self.gantry.travel_m, *self.arm.joint_upper])

    @property
    def qd_max(self) -> np.ndarray:
        """(7,) speed limits after the safety scale: [m/s, rad/s x 6]."""
        return self.safety.speed_scale * np.array([self.gantry.max_speed_m_s, *self.arm.max_speed])

    @property
    def qdd_max(self) -> np.ndarray:
        """(7,) acceleration limits after the safety scale: [m/s^2, rad/s^2 x 6]."""
        return self.safety.accel_scale * np.array([self.gantry.max_accel_m_s2, *self.arm.max_accel])

    def q_home(self) -> np.ndarray:
        """A safe home: gantry mid-travel, socket pointing straight down 0.15 m above the centre of
        the pack's cover (TCP at (1.05, 0, 1.01) m in `world`, tcp x along world x), elbow above
        the wrist; it passes the IK's filters (wrist-plate clearance 0.72 m, plate-elbow-wrist
        triangle 0.13 m^2). Closed-form family 7 of `rapid.kinematics.ur_ik`."""
        return np.array(
            [self.gantry.travel_m / 2, 2.0003, -0.5331, -2.2132, 2.7463, -2.7121, 1.5708]
        )

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray | bool:
        q = np.asarray(q, dtype=float)
        ok = np.all((q >= self.q_lower - tol) & (q <= self.q_upper + tol), axis=-1)
        return bool(ok) if ok.ndim == 0 else ok

    # ---- fixed transforms ---------------------------------------------------------------------
    def T_world_gantry(self, q0: float | np.ndarray) -> np.ndarray:
        """Plate pose for gantry position(s) q0 [m]; shape `(..., 4, 4)`."""
        q0 = np.asarray(q0, dtype=float)
        T = np.broadcast_to(self.gantry.origin.matrix(), (*q0.shape, 4, 4)).copy()
        T[..., :3, 3] += q0[..., None] * (
            self.gantry.origin.matrix()[:3, :3] @ self.gantry.axis.array()
        )
        return T

    def T_gantry_urbase(self) -> np.ndarray:
        return self.gantry.base_mount.matrix()

    def T_tool0_tcp(self) -> np.ndarray:
        return self.tool.T_tool0_tcp()

    def T_tool0_camera(self) -> np.ndarray:
        return self.camera.mount.matrix()

    def T_world_battery(self) -> np.ndarray:
        return self.battery.placement.matrix()

    # ---- persistence --------------------------------------------------------------------------
    @classmethod
    def default(cls) -> CellSpec:
        """The research cell."""
        return cls()

    @classmethod
    def load(cls, path: str) -> CellSpec:
        """Load and validate a `cell.toml`; errors name the TOML path at fault."""
        from rapid.cell.toml_io import load_cell

        return load_cell(path)

    def save(self, path: str) -> None:
        from rapid.cell.toml_io import save_cell

        save_cell(self, path)

    def to_toml(self) -> str:
        from rapid.cell.toml_io import dumps_cell

        return dumps_cell(self)
