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
solution. Angles come back in [-pi, pi]; every joint's other representatives (`+/- 2 pi`) are the
caller's choice (see `nearest_representatives`).

Paths with identical results: `URAnalyticIK.solve` is a scalar path for a single pose (numpy call
overhead would dominate at that size), either compiled (`rapid.kinematics.compiled.ur_solve_one`,
numba: the same formulas in the same order, one native call, a few us) or pure Python (`math`);
`backend="auto"` takes the compiled one when numba imports, `"numpy"` the pure-Python one (the
package's non-compiled path, as in `GantryIK`). `URAnalyticIK.solve_batch` vectorises over any
number of poses with numpy in both. Frames: `T_base_tool0` is the flange (DH frame 6) in the UR's DH
base frame; lengths in m, angles in rad.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Literal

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


def _wrap_np(x: np.ndarray) -> np.ndarray:
    """Angles in [-pi, pi] (faster than a floating-point modulo at small sizes)."""
    return x - _TAU * np.rint(x * (1.0 / _TAU))


class URAnalyticIK:
    """Closed-form IK for a UR-type arm described by standard DH parameters.

    Args:
        arm: the arm; its DH table must have the UR structure (alpha = pi/2, 0, 0, pi/2, -pi/2, 0;
            a1 = a4 = a5 = a6 = 0; d2 = d3 = 0), else `KinematicsError`.
        singular_tol: families whose singularity measure is below this are dropped.
        backend: the scalar `solve`'s: "compiled" (numba; `KinematicsError` when it is missing),
            "numpy" (pure Python) or "auto" (compiled when numba imports); `self.backend` says
            which. Both return the same solutions.
    """

    def __init__(
        self,
        arm: ArmSpec | None = None,
        singular_tol: float = DEFAULT_SINGULAR_TOL,
        backend: Literal["auto", "compiled", "numpy"] = "auto",
    ):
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
        self._consts = (
            *(self.d1, self.a2, self.a3, self.d4, self.d5, self.d6),
            *(self._c3_off, self._k_c3, self.singular_tol),
        )
        self._kernel = None
        self.backend: Literal["compiled", "numpy"] = self._select_backend(backend)

    def _select_backend(self, backend: str) -> Literal["compiled", "numpy"]:
        compiled = compiled_kernels(backend)
        if compiled is None:
            return "numpy"
        self._kernel = compiled.ur_solve_one
        self._kernel_consts = np.array(self._consts, dtype=float)
        return "compiled"

    def _solve_compiled(self, T_base_tool0) -> tuple[np.ndarray, np.ndarray] | None:
        """`(q (n, 6), family (n,))` from the compiled kernel, or None for input it does not take
        (not a numeric (4, 4)): the Python path then decides (and words the error)."""
        try:
            T = np.ascontiguousarray(T_base_tool0, dtype=float)
        except (TypeError, ValueError):
            return None
        if T.shape != (4, 4):
            return None
        if not T.flags.writeable:  # numba types read-only arrays apart: keep one specialisation
            T = T.copy()
        status, q, fam = self._kernel(T, self._kernel_consts)
        if status:
            raise KinematicsError("T_base_tool0 contains NaN or inf")
        return q, fam

    # ---- scalar path ---------------------------------------------------------------------------
    def solve(self, T_base_tool0: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
        """All non-singular solutions for one flange pose; `(n, 6)` [rad], n <= 8, in family order.

        `T_base_tool0` is a 4x4 (numpy array or nested sequence). An unreachable or singular pose
        gives shape `(0, 6)`. Malformed input raises `KinematicsError`.
        """
        if self._kernel is not None:
            out = self._solve_compiled(T_base_tool0)
            if out is not None:
                return out[0]
        flat = self._solve_flat(T_base_tool0, None)
        return np.fromiter(flat, float, len(flat)).reshape(-1, 6)

    def solve_list(
        self, T_base_tool0: np.ndarray | Sequence[Sequence[float]]
    ) -> list[tuple[int, tuple[float, ...]]]:
        """As `solve`, but `(family, (t1, ..., t6))` pairs; family as in the module docstring."""
        if self._kernel is not None:
            out = self._solve_compiled(T_base_tool0)
            if out is not None:
                q, f = out
                return [(k, tuple(row)) for k, row in zip(f.tolist(), q.tolist(), strict=True)]
        fam: list[int] = []
        flat = self._solve_flat(T_base_tool0, fam)
        return [(f, tuple(flat[6 * i : 6 * i + 6])) for i, f in enumerate(fam)]

    def _solve_flat(self, T_base_tool0, fam: list[int] | None) -> list[float]:
        """The scalar closed form; solutions concatenated in one flat list (6 per solution)."""
        try:
            rows = T_base_tool0.tolist() if isinstance(T_base_tool0, np.ndarray) else T_base_tool0
            (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = (
                rows[0],
                rows[1],
                rows[2],
            )
            if not math.isfinite(
                px + py + pz + r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22
            ):
                raise KinematicsError("T_base_tool0 contains NaN or inf")
        except (TypeError, ValueError, IndexError, AttributeError) as exc:
            raise KinematicsError(f"T_base_tool0 must be a finite 4x4 transform: {exc}") from None
        d1, a2, a3, d4, d5, d6, c3_off, k_c3, tol = self._consts
        atan2, sqrt, pi, tau = math.atan2, math.sqrt, _PI, _TAU
        out: list[float] = []
        # 1. shoulder: wrist centre w = p05, w . z1 = d4, z1 = (s1, -c1, 0)
        wx, wy, wz = px - d6 * r02, py - d6 * r12, pz - d6 * r22
        rr = wx * wx + wy * wy
        disc = rr - d4 * d4
        if disc < tol * tol:
            return out  # unreachable (wrist centre inside the d4 cylinder) or shoulder-singular
        sq = sqrt(disc)
        inv = 1.0 / rr
        y0 = wz - d1
        for ks in (0, 1):
            r1x = -sq if ks else sq  # x1 . w: the shoulder root
            c1 = (wx * r1x - wy * d4) * inv
            s1 = (wy * r1x + wx * d4) * inv
            t1 = atan2(s1, c1)
            # 2. wrist: u = R^T z1 (z1 in flange coordinates) = (s5 c6, -s5 s6, c5)
            ux = r00 * s1 - r10 * c1
            uy = r01 * s1 - r11 * c1
            c5 = r02 * s1 - r12 * c1
            s5 = sqrt(ux * ux + uy * uy)
            if s5 < tol:
                continue  # wrist singular: joints 4 and 6 aligned
            t5 = atan2(s5, c5)
            t6 = atan2(-uy, ux)
            c6, s6 = ux / s5, -uy / s5
            # x1 . (columns of R); p04 = w + d5 (s6 x6 + c6 y6); x4 = c5 (c6 x6 - s6 y6) - s5 z6
            e0 = c1 * r00 + s1 * r10
            e1 = c1 * r01 + s1 * r11
            e2 = c1 * r02 + s1 * r12
            xd = s6 * e0 + c6 * e1
            az = s6 * r20 + c6 * r21
            t234 = atan2(c5 * (c6 * r20 - s6 * r21) - s5 * r22, c5 * (c6 * e0 - s6 * e1) - s5 * e2)
            for kw in (0, 1):
                if kw:  # the other wrist root flips s5, c6, s6 (and x4)
                    t5, dd = -t5, -d5
                    t6 = t6 - pi if t6 >= 0.0 else t6 + pi
                    t234 = t234 - pi if t234 >= 0.0 else t234 + pi
                else:
                    dd = d5
                # 3. planar 3R (joints 2-4) in frame 1
                X = r1x + dd * xd
                Y = y0 + dd * az
                c3 = (X * X + Y * Y - c3_off) * k_c3
                s3sq = 1.0 - c3 * c3
                if s3sq < tol * tol:
                    continue  # out of reach, or elbow singular (stretched / folded)
                s3 = sqrt(s3sq)
                phi = atan2(Y, X)
                beta = atan2(a3 * s3, a2 + a3 * c3)
                t3 = atan2(s3, c3)
                t2a = (phi - beta + pi) % tau - pi
                t2b = (phi + beta + pi) % tau - pi
                out += (
                    t1,
                    t2a,
                    t3,
                    (t234 - t2a - t3 + pi) % tau - pi,
                    t5,
                    t6,
                    t1,
                    t2b,
                    -t3,
                    (t234 - t2b + t3 + pi) % tau - pi,
                    t5,
                    t6,
                )
                if fam is not None:
                    fam += (4 * ks + 2 * kw, 4 * ks + 2 * kw + 1)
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
        positions `p` `(N, 3)` [m]. Returns `q (N, 8, 6)`, `valid (N, 8)`.

        Shapes run (N, 2) for the shoulder, (N, 2, 2) for the wrist and (N, 2, 2, 2) for the elbow;
        the second root of each pair is derived from the first (t5 -> -t5, t6 -> t6 + pi,
        t3 -> -t3, ...) instead of being recomputed.
        """
        d1, a2, a3, d4, d5, d6 = self.d1, self.a2, self.a3, self.d4, self.d5, self.d6
        tol = self.singular_tol
        p = np.asarray(p, dtype=float)
        R = np.asarray(R, dtype=float)
        n = p.shape[0]
        if R.ndim == 2:  # shared rotation: Python floats broadcast for free
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        else:
            Rt = R.reshape(n, 9).T[:, :, None]  # (9, N, 1): broadcasts against (N, 2)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = Rt
        sgn = _SIGN
        # 1. shoulder (N, 2): wrist centre w = p - d6 z6
        w = p - d6 * R[:, 2] if R.ndim == 2 else p - d6 * R[:, :, 2]
        wx, wy, wz = w[:, 0:1], w[:, 1:2], w[:, 2:3]  # (N, 1)
        disc = wx * wx + wy * wy - d4 * d4
        ok_s = disc >= tol * tol  # (N, 1)
        r1x = np.sqrt(np.maximum(disc, 0.0)) * sgn  # x1 . w for the two shoulder roots
        t1 = np.arctan2(wy, wx) + np.arctan2(d4, r1x)
        c1, s1 = np.cos(t1), np.sin(t1)
        # 2. wrist: u = R^T z1 = (s5 c6, -s5 s6, c5); first root s5 > 0
        ux = r00 * s1 - r10 * c1
        uy = r01 * s1 - r11 * c1
        c5 = r02 * s1 - r12 * c1
        s5 = np.hypot(ux, uy)
        ok_w = s5 >= tol  # (N, 2)
        t5 = np.arctan2(s5, c5)
        t6 = np.arctan2(-uy, ux)
        c6, s6 = np.cos(t6), np.sin(t6)
        # second wrist root flips s5, c6, s6: p04 = w +/- d5 (s6 x6 + c6 y6),
        # x4 = +/-(c5 (c6 x6 - s6 y6) - s5 z6); e = x1 . (x6, y6, z6)
        e0 = c1 * r00 + s1 * r10
        e1 = c1 * r01 + s1 * r11
        e2 = c1 * r02 + s1 * r12
        Xd = s6 * e0 + c6 * e1
        az = s6 * r20 + c6 * r21
        t234 = np.arctan2(c5 * (c6 * r20 - s6 * r21) - s5 * r22, c5 * (c6 * e0 - s6 * e1) - s5 * e2)
        X0 = r1x
        dd = d5 * sgn  # (2,)
        X = X0[..., None] + Xd[..., None] * dd  # (N, 2, 2)
        Y = (wz - d1)[..., None] + az[..., None] * dd
        # 3. elbow (N, 2, 2) -> (N, 2, 2, 2)
        c3 = (X * X + Y * Y - self._c3_off) * self._k_c3
        s3sq = 1.0 - c3 * c3
        ok_e = s3sq >= tol * tol
        s3 = np.sqrt(np.maximum(s3sq, 0.0))
        # |c3| > 1 (out of reach) leaves s3 = 0: finite angles, and the family is invalid anyway
        phi = np.arctan2(Y, X)
        beta = np.arctan2(a3 * s3, a2 + a3 * c3)
        t3 = np.arctan2(s3, c3)
        shape = (n, 2, 2, 2)
        q = np.empty((*shape, 6))
        q[..., 0] = _wrap_np(t1)[:, :, None, None]
        t2 = phi[..., None] - beta[..., None] * sgn
        q[..., 1] = _wrap_np(t2)
        q[..., 2] = t3[..., None] * sgn
        t234w = t234[..., None] + _WRIST_SHIFT  # (N, 2, 2): second wrist root + pi
        q[..., 3] = _wrap_np(t234w[..., None] - t2 - q[..., 2])
        t5w = t5[..., None] * sgn
        q[..., 4] = t5w[..., None]
        t6w = t6[..., None] + _WRIST_SHIFT
        q[..., 5] = _wrap_np(t6w)[..., None]
        valid = ok_s[:, :, None, None] & ok_w[:, :, None, None] & ok_e[..., None]
        valid = np.broadcast_to(valid, shape)
        return q.reshape(n, N_FAMILIES, 6), valid.reshape(n, N_FAMILIES)


_SIGN = np.array([1.0, -1.0])
_WRIST_SHIFT = np.array([0.0, math.pi])


def compiled_kernels(backend: str):
    """The `rapid.kinematics.compiled` module for `backend` "compiled" or "auto", None for "numpy"
    or for "auto" when it cannot load; `KinematicsError` for "compiled" without it or a bad name.

    Shared by `URAnalyticIK` and `GantryIK`. "auto" falls back on any load failure (numba missing:
    silently; numba present but failing, e.g. no writable cache location: with a warning).
    """
    if backend not in ("auto", "compiled", "numpy"):
        raise KinematicsError(f"backend must be 'auto', 'compiled' or 'numpy', got {backend!r}")
    if backend == "numpy":
        return None
    try:
        from rapid.kinematics import compiled
    except Exception as exc:
        if backend == "compiled":
            raise KinematicsError(
                f"backend='compiled' needs numba ({type(exc).__name__}: {exc}); install it "
                "(`pip install numba`) or use backend='numpy'"
            ) from None
        if not isinstance(exc, ImportError):
            warnings.warn(
                f"compiled IK kernels unavailable ({type(exc).__name__}: {exc}); using numpy",
                RuntimeWarning,
                stacklevel=3,
            )
        return None
    return compiled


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
