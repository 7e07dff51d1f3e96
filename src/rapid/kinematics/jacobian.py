"""Geometric Jacobian of the 7-DoF chain and Yoshikawa manipulability, vectorised over batches.

`J` is 6 x 7, rows `[v; omega]` (linear velocity of a frame's origin [m/s], angular velocity
[rad/s]), both expressed in `world`; column 0 is the gantry (prismatic: `[axis_world; 0]`), columns
1..6 the arm joints (revolute: `[z x (p_frame - p_joint); z]`, joint i turning about DH z_{i-1}); for `link{k}` the
columns of joints after k are zero.

The manipulability `sqrt(det(J J^T))` does not depend on which frame's origin the linear rows refer
to, nor on the frame they are expressed in: moving the reference point maps `J` to `M J` with the
unimodular `M = [[I, -[r]x], [0, I]]`, rotating it to `diag(R, R) J`, and neither changes
`det(J J^T)`. So it is computed in the UR base frame (`arm_manipulability`) inside the IK.
"""

from __future__ import annotations

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.kinematics.fk import check_q, forward_kinematics

__all__ = ["jacobian", "manipulability", "ur_gantry_manipulability", "JACOBIAN_FRAMES"]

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
    # link k moves with joints 1..k only; the tool frames with all six
    n_arm = int(frame[4:]) if frame.startswith("link") else 6
    for i, name in enumerate(parents[:n_arm], start=1):
        z = frames[name][..., :3, 2]
        p = frames[name][..., :3, 3]
        J[..., :3, i] = np.cross(z, p_ee - p)
        J[..., 3:, i] = z
    return J


def manipulability(spec: CellSpec, q: np.ndarray) -> np.ndarray | float:
    """Yoshikawa manipulability `sqrt(det(J J^T))` of the 6 x 7 Jacobian, for `q` `(..., 7)`.

    Exact closed form (`ur_gantry_manipulability`; equal to `det(J J^T)` of `jacobian` to rounding,
    see the tests), exactly 0 at a singularity of the chain. Units mix m and rad.
    """
    q = check_q(q)
    dh = spec.arm.dh
    axis_world = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
    R_world_base = (spec.gantry.origin.matrix() @ spec.T_gantry_urbase())[:3, :3]
    w = ur_gantry_manipulability(
        q[..., 1:], R_world_base.T @ axis_world, (dh[0].d, dh[1].a, dh[2].a, dh[3].d, dh[4].d)
    )
    return float(w) if np.ndim(w) == 0 else w


def ur_gantry_manipulability(
    q_arm: np.ndarray, axis_base: np.ndarray, dh: tuple[float, float, float, float, float]
) -> np.ndarray:
    """Closed-form Yoshikawa index of `[gantry | UR arm]` for arm angles `q_arm` `(..., 6)`.

    `axis_base` is the gantry direction in the UR base frame, `dh = (d1, a2, a3, d4, d5)`. Exact
    (polynomial in sines and cosines, so no division: 0 at a singularity, never NaN) and much
    cheaper than `det(J J^T)` on small batches. Derivation: by Cauchy-Binet, with J_a the arm's 6x6
    block and g the gantry column, `det(J J^T) = det(J_a)^2 + sum_i det(J_a with column i := g)^2`
    and, by Cramer, `det(J_a with column i := g) = det(J_a) x_i` where `J_a x = g`. In frame 1 with
    the wrist centre as reference point, joints 5 and 6 have no linear part, so `x` follows from
    the shoulder row, the 2x2 wrist block and a 3x3 planar block; `det(J_a) = X5 s5 a2 a3 s3` with
    `X5` the wrist centre's distance from the z0-z1 plane. Multiplying through by `det(J_a)` gives
    the numerators below.
    """
    d1, a2, a3, d4, d5 = dh
    q = np.asarray(q_arm, dtype=float)
    t1, t2, t3, t4, t5 = q[..., 0], q[..., 1], q[..., 2], q[..., 3], q[..., 4]
    c1, s1 = np.cos(t1), np.sin(t1)
    c2, s2 = np.cos(t2), np.sin(t2)
    t23 = t2 + t3
    c23, s23 = np.cos(t23), np.sin(t23)
    t234 = t23 + t4
    c234, s234 = np.cos(t234), np.sin(t234)
    c5, s5 = np.cos(t5), np.sin(t5)
    ax, ay, az = (float(v) for v in axis_base)
    a1x = c1 * ax + s1 * ay  # gantry direction in frame 1
    a1y = az
    a1z = s1 * ax - c1 * ay
    x4, y4 = d5 * s234, -d5 * c234  # planar offsets of the wrist centre from joints 4, 3, 2
    x3, y3 = a3 * c23 + x4, a3 * s23 + y4
    x2, y2 = a2 * c2 + x3, a2 * s2 + y3
    detm = a2 * a3 * np.sin(t3)
    delta = x2 * s5 * detm
    n1 = -a1z * s5 * detm
    n5 = c234 * n1
    n6 = -a1z * s234 * detm
    b0 = s5 * (x2 * a1x + d4 * a1z)
    b1 = x2 * s5 * a1y
    b2 = c5 * s234 * a1z
    n2 = b0 * (x3 - x4) + y3 * (b1 - b2 * x4) - y4 * (b1 - b2 * x3)
    n3 = -y2 * (b1 - b2 * x4) - b0 * (x2 - x4) - y4 * (x2 * b2 - b1)
    n4 = -y2 * (x3 * b2 - b1) + y3 * (x2 * b2 - b1) + b0 * (x2 - x3)
    return np.sqrt(delta * delta + n1 * n1 + n2 * n2 + n3 * n3 + n4 * n4 + n5 * n5 + n6 * n6)
