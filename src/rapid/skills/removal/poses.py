"""Task and view poses: the paper's orientation rule, reachable yaws, the servo's seat-to-view offset.

Task-pose orientation (the paper's rule) from the centroid C = (x, y, z) expressed in the arm's
base frame at the gantry position nearest to it: z = (0, 0, -1) (socket down), y = normalise(-x, -y,
0), x = y x z. Frames: `world` unless named; units SI.
"""

from __future__ import annotations

import math

import numpy as np

from rapid.errors import KinematicsError, WorkspaceViolation
from rapid.geometry import invert

__all__ = [
    "task_pose",
    "yawed",
    "plausible_depth",
    "seat_to_view",
    "solve_task",
    "camera_view_pose",
]

_YAWS = (0.0, math.pi, math.pi / 2, -math.pi / 2)
SERVO_REACH_M = 0.01
"""How far around a view pose the servo's steps are checked free (its corrections are the
estimate's error, a few mm) [m]."""


def _normalise(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


def task_pose(spec, p_world: np.ndarray, q_now: np.ndarray | None = None) -> np.ndarray:
    """The task pose `T_world_tcp` for a fastener centroid (the paper's orientation rule)."""
    p = np.asarray(p_world, dtype=float)
    q0 = float(np.clip(p[0] - spec.gantry.origin.position.x, 0.0, spec.gantry.travel_m))
    T_wb = spec.T_world_gantry(q0) @ spec.T_gantry_urbase()
    c = (invert(T_wb) @ np.append(p, 1.0))[:3]
    y = _normalise(np.array([-c[0], -c[1], 0.0]))
    if float(np.linalg.norm(y)) < 0.5:
        y = np.array([0.0, 1.0, 0.0])
    # the rule is stated in the base frame (its z points down here): map it to world
    R_wb = T_wb[:3, :3]
    y_w = _normalise(R_wb @ y)
    y_w[2] = 0.0
    y_w = _normalise(y_w)
    z_w = np.array([0.0, 0.0, -1.0])
    x_w = np.cross(y_w, z_w)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x_w, y_w, z_w, p
    return T


def yawed(T: np.ndarray, yaw: float) -> np.ndarray:
    """`T` turned by `yaw` [rad] about its own z."""
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ Rz
    return out


def plausible_depth(
    Z_m: float, T_world_camera: np.ndarray, x: float, y: float, z_head_m: float
) -> float:
    """The head's depth along the camera's axis: the measured median `Z_m` unless a stray depth
    (a ghost on the metal, the cover's edge in the box) puts it more than 5 mm off the depth at
    which the ray through (x, y) meets the head's expected height `z_head_m` (world z)."""
    ray = T_world_camera[:3, :3] @ np.array([x, y, 1.0])
    if abs(ray[2]) < 1e-6:
        return Z_m
    Z_geo = (z_head_m - T_world_camera[2, 3]) / ray[2]
    return Z_m if abs(Z_m - Z_geo) <= 0.005 else float(Z_geo)


def seat_to_view(spec, standoff_m: float) -> np.ndarray:
    """`T_seat_view`: the TCP of the servo view relative to the TCP of a seat (tool frame; no
    rotation): the nominal hand-eye transform's camera looks along its optical axis at the
    seat point from `standoff_m`. A fixed offset: only its constancy matters."""
    T_tcp_cam = invert(spec.T_tool0_tcp()) @ spec.T_tool0_camera()
    T_seat_cam = np.eye(4)
    T_seat_cam[:3, :3] = T_tcp_cam[:3, :3]
    T_seat_cam[:3, 3] = -T_tcp_cam[:3, 2] * standoff_m
    return T_seat_cam @ invert(T_tcp_cam)


def solve_task(cell, T_task: np.ndarray, lift_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A reachable yaw of the task pose lifted by `lift_m` along its z: (T, q), the configuration
    one from which the straight approach and the descent onto the task pose stay free."""
    err: Exception | None = None
    for yaw in _YAWS:
        T = yawed(T_task, yaw)
        T[:3, 3] = T_task[:3, 3] - lift_m * T[:3, 2]
        T_contact = T.copy()
        T_contact[:3, 3] = T_task[:3, 3]
        try:
            return T, cell.solve(T, approach_to=T_contact)
        except (KinematicsError, WorkspaceViolation) as exc:
            err = exc
    raise err  # type: ignore[misc]


def camera_view_pose(
    cell,
    spec,
    T_seat_view: np.ndarray,
    p_world: np.ndarray,
    first: int = 0,
    hover_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose that puts the camera's optical axis through `p_world` at the standoff (the
    configuration the collision model accepts with the servo's steps around it, which keeps the
    arm out of the camera's view; with `hover_m`, weighing the move on to the hover `hover_m`
    above the seat the view looks at), trying the yaws from the `first`: (T, q)."""
    T_task = task_pose(spec, p_world)
    err: Exception | None = None
    for yaw in _YAWS[first:] + _YAWS[:first]:
        T_seat = yawed(T_task, yaw)
        T_wt = T_seat @ T_seat_view
        T_hover = None
        if hover_m is not None:
            T_hover = T_seat.copy()
            T_hover[:3, 3] -= hover_m * T_seat[:3, 2]
        try:
            return T_wt, cell.solve(T_wt, neighbourhood_m=SERVO_REACH_M, then=T_hover)
        except (KinematicsError, WorkspaceViolation) as exc:
            err = exc
    raise err  # type: ignore[misc]
