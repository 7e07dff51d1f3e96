"""Forward kinematics of the 7-DoF chain q = [gantry_m, j1..j6], vectorised over batches.

Standard DH for the arm: T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i). Frames returned
(all `T_world_<frame>`): `gantry`, `ur_base`, `link1`..`link6` (DH frames; `link6` is `tool0`),
`tool0`, `tcp`, `camera`.
"""

from __future__ import annotations

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError

__all__ = ["dh_transform", "arm_link_transforms", "forward_kinematics", "fk_tcp", "check_q"]


def check_q(q: np.ndarray, dof: int = 7) -> np.ndarray:
    """Validate joint vector(s) `(..., dof)`: finite floats. Returns a float array."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (dof,):
        raise KinematicsError(f"joint vector needs shape (..., {dof}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise KinematicsError("joint vector contains NaN or inf")
    return q


def dh_transform(theta: np.ndarray, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH transform(s) for joint angle(s) `theta` [rad]; shape `(..., 4, 4)`."""
    theta = np.asarray(theta, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros((*theta.shape, 4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def arm_link_transforms(spec: CellSpec, theta: np.ndarray) -> list[np.ndarray]:
    """`T_urbase_link{i}` for i = 1..6, for arm angles `(..., 6)` [rad]."""
    theta = np.asarray(theta, dtype=float)
    out = []
    T = None
    for i, row in enumerate(spec.arm.dh):
        Ti = dh_transform(theta[..., i], row.d, row.a, row.alpha)
        T = Ti if T is None else T @ Ti
        out.append(T)
    return out


def forward_kinematics(spec: CellSpec, q: np.ndarray) -> dict[str, np.ndarray]:
    """All named frames in `world` for configuration(s) `q` `(..., 7)` [m, rad]."""
    q = check_q(q)
    T_world_gantry = spec.T_world_gantry(q[..., 0])
    T_world_base = T_world_gantry @ spec.T_gantry_urbase()
    frames = {"gantry": T_world_gantry, "ur_base": T_world_base}
    for i, T in enumerate(arm_link_transforms(spec, q[..., 1:]), start=1):
        frames[f"link{i}"] = T_world_base @ T
    frames["tool0"] = frames["link6"]
    frames["tcp"] = frames["tool0"] @ spec.T_tool0_tcp()
    frames["camera"] = frames["tool0"] @ spec.T_tool0_camera()
    return frames


def fk_tcp(spec: CellSpec, q: np.ndarray) -> np.ndarray:
    """`T_world_tcp` for configuration(s) `q` `(..., 7)`."""
    return forward_kinematics(spec, q)["tcp"]
