"""Geometric Jacobian of the 7-DoF chain and Yoshikawa manipulability, vectorised over batches.

`J` is 6 x 7, rows `[v; omega]` (linear velocity of a frame's origin [m/s], angular velocity
[rad/s]), both expressed in `world`; column 0 is the gantry (prismatic: `[axis_world; 0]`), columns
1..6 the arm joints (revolute: `[z x (p_frame - p_joint); z]`, joint i turning about DH z_{i-1}).

The manipulability `sqrt(det(J J^T))` does not depend on which frame's origin the linear rows refer
to, nor on the frame they are expressed in: moving the reference point maps `J` to `M J` with the
unimodular `M = [[I, -[r]x], [0, I]]`, rotating it to `diag(R, R) J`, and neither changes
`det(J J^T)`. So it is computed in the UR base frame (`arm_manipulability`) inside the IK.
"""

from __future__ import annotations

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.kinematics.fk import check_q, forward_kinematics

__all__ = ["jacobian", "manipulability", "JACOBIAN_FRAMES"]

JACOBIAN_FRAMES = ("tcp", "tool0", "camera", "link1", "link2", "link3", "link4", "link5", "link6")


def jacobian(spec: CellSpec, q: np.ndarray, frame: str = "tcp") -> np.ndarray:
    """Geometric Jacobian `(..., 6, 7)` in `world` at the origin of `frame`, for `q` `(..., 7)`.

    Args:
        spec: the cell.
        q: configuration(s) `[gantry_m, j1..j6]` [m, rad].
        frame: whose origin's linear velocity the first three rows give; one of `JACOBIAN_FRAMES`.
    """
    if frame not in JACOBIAN_FRAMES:
        from rapid.errors import KinematicsError

        raise KinematicsError(f"frame {frame!r} is not one of {', '.join(JACOBIAN_FRAMES)}")
    q = check_q(q)
    frames = forward_kinematics(spec, q)
    p_ee = frames[frame][..., :3, 3]
    J = np.zeros((*q.shape[:-1], 6, 7))
    axis_world = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
    J[..., :3, 0] = axis_world
    parents = ["ur_base", "link1", "link2", "link3", "link4", "link5"]
    for i, name in enumerate(parents, start=1):
        z = frames[name][..., :3, 2]
        p = frames[name][..., :3, 3]
        J[..., :3, i] = np.cross(z, p_ee - p)
        J[..., 3:, i] = z
    return J


def manipulability(spec: CellSpec, q: np.ndarray) -> np.ndarray | float:
    """Yoshikawa manipulability `sqrt(det(J J^T))` of the 6 x 7 Jacobian, for `q` `(..., 7)`.

    Units: the determinant mixes metres and radians (m^3 for the linear rows); 0 at a singularity.
    """
    J = jacobian(spec, q)
    det = np.linalg.det(J @ np.swapaxes(J, -1, -2))
    w = np.sqrt(np.maximum(det, 0.0))
    return float(w) if np.ndim(w) == 0 else w
