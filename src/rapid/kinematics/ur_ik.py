"""Closed-form inverse kinematics of a UR arm (UR16e by default), all eight solution families.

The UR's last three axes are not concurrent, but axes 5 and 6 intersect at the *wrist centre*
`p05 = p06 - d6 * z6` (the origin of DH frame 5), and joints 2-4 are parallel. That decouples the
problem (Hawkins' derivation, written here with `atan2` throughout so nothing divides by a vanishing
sine and nothing takes `acos` of a rounded cosine):

1. shoulder `theta1` (2 roots): `p05 . z1 = d4`, with `z1 = (sin t1, -cos t1, 0)`;
2. wrist `theta5` (2 roots): `cos t5 = z6 . z1`, `|sin t5| = |(x6 . z1, y6 . z1)|`;
3. `theta6` from `x6 . z1 = s5 c6`, `y6 . z1 = -s5 s6`;
4. the planar 3R chain (joints 2, 3, 4) in frame 1: elbow `theta3` (2 roots) from the law of
   cosines, then `theta2` and `theta4 = theta234 - theta2 - theta3`.

Family index `k = 4 * shoulder + 2 * wrist + elbow` (each bit 0 for the `+` root) is stable: the same
`k` is the same branch for every pose. Singular families are *dropped*, never returned with NaNs or
an arbitrary free joint: shoulder (`p05` in the plane of z0 and z1: the two shoulder roots merge),
wrist (`sin t5 ~ 0`: joints 4 and 6 aligned, a one-parameter family) and elbow (`sin t3 ~ 0`:
stretched or folded); a measure below `singular_tol` removes the family. Unreachable poses give no
solution. Angles come back in [-pi, pi); every joint's other representatives (`+/- 2 pi`) are the
caller's choice (see `nearest_representatives`).

Two paths with identical results: `URAnalyticIK.solve` is a scalar pure-Python (`math`) path for a
single pose (numpy call overhead would dominate at that size), `URAnalyticIK.solve_batch` vectorises
over any number of poses with numpy. Frames: `T_base_tool0` is the flange (DH frame 6) in the UR's DH
base frame; lengths in m, angles in rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rapid.cell.spec import ArmSpec
from rapid.errors import KinematicsError

__all__ = [
    "URAnalyticIK",
    "ur_ik",
    "ur_ik_batch",
    "nearest_representatives",
    "DEFAULT_SINGULAR_TOL",
    "N_FAMILIES",
]

N_FAMILIES = 8
DEFAULT_SINGULAR_TOL = 1e-6
"""Singularity measures below this drop a family: |sin t5|, |sin t3| (dimensionless) and the
shoulder's distance of the wrist centre from the z0-z1 plane [m]."""

_PI = math.pi
_TAU = 2.0 * math.pi
_UR_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def _wrap(x: float) -> float:
    """Angle in [-pi, pi)."""
    return (x + _PI) % _TAU - _PI


class URAnalyticIK:
    """Closed-form IK for a UR-type arm described by standard DH parameters.

    Args:
        arm: the arm; its DH table must have the UR structure (alpha = pi/2, 0, 0, pi/2, -pi/2, 0;
            a1 = a4 = a5 = a6 = 0; d2 = d3 = 0), else `KinematicsError`.
        singular_tol: families whose singularity measure is below this are dropped.
    """

    def __init__(self, arm: ArmSpec | None = None, singular_tol: float = DEFAULT_SINGULAR_TOL):
        arm = arm if arm is not None else ArmSpec()
        dh = arm.dh
        for i, (row, alpha) in enumerate(zip(dh, _UR_ALPHA, strict=True)):
            if abs(row.alpha - alpha) > 1e-12:
                raise KinematicsError(
                    f"arm.dh[{i}].alpha = {row.alpha}: the closed form needs the UR structure "
                    f"(alpha = {alpha:.6f} for joint {i + 1})"
                )
        zero = [("a", 0), ("a", 3), ("a", 4), ("a", 5), ("d", 1), ("d", 2)]
        for name, i in zero:
            if abs(getattr(dh[i], name)) > 1e-12:
                raise KinematicsError(
                    f"arm.dh[{i}].{name} = {getattr(dh[i], name)}: must be 0 for the UR closed form"
                )
        if abs(dh[1].a) < 1e-9 or abs(dh[2].a) < 1e-9:
            raise KinematicsError(
                "arm.dh[1].a and arm.dh[2].a (upper arm, forearm) must be non-zero"
            )
        if not singular_tol > 0:
            raise KinematicsError(f"singular_tol must be positive, got {singular_tol}")
        self.arm = arm
        self.singular_tol = float(singular_tol)
        self.d1, self.a2, self.a3 = dh[0].d, dh[1].a, dh[2].a
        self.d4, self.d5, self.d6 = dh[3].d, dh[4].d, dh[5].d
        self._k_c3 = 1.0 / (2.0 * self.a2 * self.a3)
        self._c3_off = self.a2 * self.a2 + self.a3 * self.a3

    # ---- scalar path ---------------------------------------------------------------------------
    def solve(self, T_base_tool0: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
        """All non-singular solutions for one flange pose; `(n, 6)` [rad], n <= 8, in family order.

        `T_base_tool0` is a 4x4 (numpy array or nested sequence). An unreachable or singular pose
        gives shape `(0, 6)`. Malformed input raises `KinematicsError`.
        """
        sols = self.solve_list(T_base_tool0)
        if not sols:
            return np.empty((0, 6))
        return np.array(sols)

    def solve_list(
        self, T_base_tool0: np.ndarray | Sequence[Sequence[float]], families: bool = False
    ) -> list:
        """As `solve`, but a list of 6-tuples (or `(family, tuple)` pairs when `families`)."""
        try:
            rows = T_base_tool0.tolist() if isinstance(T_base_tool0, np.ndarray) else T_base_tool0
            (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = (
                rows[0][:4],
                rows[1][:4],
                rows[2][:4],
            )
        except (TypeError, ValueError, IndexError, AttributeError) as exc:
            raise KinematicsError(f"T_base_tool0 must be a 4x4 transform: {exc}") from None
        s = px + py + pz + r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22
        if not math.isfinite(s):
            raise KinematicsError("T_base_tool0 contains NaN or inf")
        d1, a2, a3, d4, d5, d6 = self.d1, self.a2, self.a3, self.d4, self.d5, self.d6
        tol = self.singular_tol
        atan2, cos, sin, sqrt = math.atan2, math.cos, math.sin, math.sqrt
        pi, tau = _PI, _TAU
        out: list = []
        # 1. shoulder: wrist centre p05 . z1 = d4
        wx, wy, wz = px - d6 * r02, py - d6 * r12, pz - d6 * r22
        disc = wx * wx + wy * wy - d4 * d4
        if disc < tol * tol:
            return out  # unreachable (wrist centre inside the d4 cylinder) or shoulder-singular
        sq = sqrt(disc)
        psi = atan2(wy, wx)
        for ks in (0, 1):
            t1 = psi + atan2(d4, -sq if ks else sq)
            c1, s1 = cos(t1), sin(t1)
            t1 = (t1 + pi) % tau - pi
            # 2. wrist: u = R^T z1 (z1 in flange coordinates) = (s5 c6, -s5 s6, c5)
            ux = r00 * s1 - r10 * c1
            uy = r01 * s1 - r11 * c1
            c5 = r02 * s1 - r12 * c1
            s5 = sqrt(ux * ux + uy * uy)
            if s5 < tol:
                continue  # wrist singular: joints 4 and 6 aligned
            t5 = atan2(s5, c5)
            t6 = atan2(-uy, ux)
            c6, s6 = cos(t6), sin(t6)
            # the other wrist root flips s5, c6, s6: p04 = p05 +/- d5 a, x4 = +/-(c5 b - s5 z6)
            ax, ay, az = s6 * r00 + c6 * r01, s6 * r10 + c6 * r11, s6 * r20 + c6 * r21
            bx = c5 * (c6 * r00 - s6 * r01) - s5 * r02
            by = c5 * (c6 * r10 - s6 * r11) - s5 * r12
            bz = c5 * (c6 * r20 - s6 * r21) - s5 * r22
            t234 = atan2(bz, c1 * bx + s1 * by)
            for kw in (0, 1):
                if kw:
                    t5, t6 = -t5, (t6 - pi if t6 >= 0.0 else t6 + pi)
                    t234 = t234 - pi if t234 >= 0.0 else t234 + pi
                    dd = -d5
                else:
                    dd = d5
                # 3. planar 3R (joints 2-4) in frame 1
                X = c1 * (wx + dd * ax) + s1 * (wy + dd * ay)
                Y = wz + dd * az - d1
                c3 = (X * X + Y * Y - self._c3_off) * self._k_c3
                s3sq = 1.0 - c3 * c3
                if s3sq < tol * tol:
                    continue  # out of reach, or elbow singular (stretched / folded)
                s3 = sqrt(s3sq)
                phi = atan2(Y, X)
                beta = atan2(a3 * s3, a2 + a3 * c3)
                t3 = atan2(s3, c3)
                kf = 4 * ks + 2 * kw
                for ke in (0, 1):
                    if ke:
                        t3, t2 = -t3, phi + beta
                    else:
                        t2 = phi - beta
                    t4 = (t234 - t2 - t3 + pi) % tau - pi
                    sol = (t1, (t2 + pi) % tau - pi, t3, t4, t5, t6)
                    out.append((kf + ke, sol) if families else sol)
        return out

    # ---- batched path --------------------------------------------------------------------------
    def solve_batch(self, T_base_tool0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All 8 families for poses `(..., 4, 4)`: `(q (..., 8, 6) [rad], valid (..., 8) bool)`.

        Invalid entries (unreachable or singular) hold finite placeholder values, never NaN.
        """
        T = np.asarray(T_base_tool0, dtype=float)
        if T.shape[-2:] != (4, 4):
            raise KinematicsError(f"T_base_tool0 needs shape (..., 4, 4), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise KinematicsError("T_base_tool0 contains NaN or inf")
        lead = T.shape[:-2]
        R = T[..., :3, :3].reshape(-1, 3, 3)
        p = T[..., :3, 3].reshape(-1, 3)
        q, valid = self.solve_components(R, p)
        return q.reshape(*lead, N_FAMILIES, 6), valid.reshape(*lead, N_FAMILIES)

    def solve_components(self, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Core of `solve_batch`: rotations `R` `(N, 3, 3)` or one `(3, 3)` shared by all, flange
        positions `p` `(N, 3)` [m]. Returns `q (N, 8, 6)`, `valid (N, 8)`."""
        d1, a2, a3, d4, d5, d6 = self.d1, self.a2, self.a3, self.d4, self.d5, self.d6
        tol = self.singular_tol
        p = np.asarray(p, dtype=float)
        R = np.asarray(R, dtype=float)
        n = p.shape[0]
        if R.ndim == 2:  # shared rotation: scalars broadcast
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
            rs = lambda v: v  # noqa: E731
        else:
            Rt = R.reshape(n, 9).T
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = (Rt[i] for i in range(9))
            rs = lambda v: v[:, None]  # noqa: E731
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        # 1. shoulder (n, 2)
        wx, wy, wz = px - d6 * r02, py - d6 * r12, pz - d6 * r22
        disc = wx * wx + wy * wy - d4 * d4
        ok_s = disc >= tol * tol
        sq = np.sqrt(np.maximum(disc, 0.0))
        psi = np.arctan2(wy, wx)
        t1 = psi[:, None] + np.arctan2(d4, np.stack([sq, -sq], axis=1))
        c1, s1 = np.cos(t1), np.sin(t1)
        # 2. wrist (n, 2) -> (n, 2, 2)
        ux = rs(r00) * s1 - rs(r10) * c1
        uy = rs(r01) * s1 - rs(r11) * c1
        c5 = rs(r02) * s1 - rs(r12) * c1
        s5a = np.hypot(ux, uy)
        ok_w = s5a >= tol
        s5 = np.stack([s5a, -s5a], axis=2)
        c5 = c5[:, :, None]
        t5 = np.arctan2(s5, c5)
        t6p = np.arctan2(-uy, ux)
        t6 = np.stack([t6p, np.where(t6p < 0.0, t6p + _PI, t6p - _PI)], axis=2)
        c6, s6 = np.cos(t6), np.sin(t6)
        r3 = (lambda v: v) if R.ndim == 2 else (lambda v: v[:, None, None])
        p4x = wx[:, None, None] + d5 * (s6 * r3(r00) + c6 * r3(r01))
        p4y = wy[:, None, None] + d5 * (s6 * r3(r10) + c6 * r3(r11))
        p4z = wz[:, None, None] + d5 * (s6 * r3(r20) + c6 * r3(r21))
        x4x = c5 * (c6 * r3(r00) - s6 * r3(r01)) - s5 * r3(r02)
        x4y = c5 * (c6 * r3(r10) - s6 * r3(r11)) - s5 * r3(r12)
        x4z = c5 * (c6 * r3(r20) - s6 * r3(r21)) - s5 * r3(r22)
        c1e, s1e = c1[:, :, None], s1[:, :, None]
        t234 = np.arctan2(x4z, c1e * x4x + s1e * x4y)
        X = c1e * p4x + s1e * p4y
        Y = p4z - d1
        c3 = (X * X + Y * Y - self._c3_off) * self._k_c3
        s3sq = 1.0 - c3 * c3
        ok_e = s3sq >= tol * tol
        s3a = np.sqrt(np.maximum(s3sq, 0.0))
        phi = np.arctan2(Y, X)
        # 3. elbow (n, 2, 2) -> (n, 2, 2, 2)
        s3 = np.stack([s3a, -s3a], axis=3)
        c3e = np.clip(c3, -1.0, 1.0)[..., None]
        t3 = np.arctan2(s3, c3e)
        t2 = phi[..., None] - np.arctan2(a3 * s3, a2 + a3 * c3e)
        t4 = t234[..., None] - t2 - t3
        shape = (n, 2, 2, 2)
        q = np.empty((*shape, 6))
        q[..., 0] = t1[:, :, None, None]
        q[..., 1] = t2
        q[..., 2] = t3
        q[..., 3] = t4
        q[..., 4] = t5[..., None]
        q[..., 5] = t6[..., None]
        q[..., [0, 1, 3]] = (q[..., [0, 1, 3]] + _PI) % _TAU - _PI
        valid = ok_s[:, None, None, None] & ok_w[:, :, None, None] & ok_e[..., None]
        valid = np.broadcast_to(valid, shape)
        return q.reshape(n, N_FAMILIES, 6), valid.reshape(n, N_FAMILIES)


_CACHE: list[URAnalyticIK] = []


def _solver(arm: ArmSpec | None) -> URAnalyticIK:
    """The solver for `arm` (None: the UR16e), cached for the last arm used."""
    if _CACHE and (arm is None and _CACHE[0].arm == ArmSpec() or _CACHE[0].arm is arm):
        return _CACHE[0]
    s = URAnalyticIK(arm)
    _CACHE[:] = [s]
    return s


def ur_ik(T_base_tool0: np.ndarray, arm: ArmSpec | None = None) -> np.ndarray:
    """All non-singular closed-form solutions `(n, 6)` [rad] for one flange pose in the UR base
    frame (scalar path). `arm` defaults to the UR16e."""
    return _solver(arm).solve(T_base_tool0)


def ur_ik_batch(
    T_base_tool0: np.ndarray, arm: ArmSpec | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """All 8 families for poses `(..., 4, 4)`: `(q (..., 8, 6), valid (..., 8))` (numpy path)."""
    return _solver(arm).solve_batch(T_base_tool0)


def nearest_representatives(
    q: np.ndarray, q_ref: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each angle in `q` `(..., n)`, the representative `q + 2 pi k` inside `[lower, upper]`
    nearest to `q_ref` `(n,)` (or broadcastable). Returns `(q_rep, within_limits (...))`.

    The joint-distance cost is separable per joint and every other IK cost term is invariant under
    2 pi shifts, so this representative is the optimum of its family; the others are dominated.
    """
    q = np.asarray(q, dtype=float)
    k = np.round((q_ref - q) / _TAU)
    r = q + _TAU * k
    r = np.where(r > upper, r - _TAU, r)
    r = np.where(r < lower, r + _TAU, r)
    ok = np.all((r >= lower - 1e-12) & (r <= upper + 1e-12), axis=-1)
    return r, ok
