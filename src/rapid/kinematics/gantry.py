"""The 7-DoF IK: closed-form UR solutions over a grid of gantry positions, filtered and ranked.

For a TCP goal `T_world_tcp` and the current configuration `q_current = [gantry_m, j1..j6]`:

1. gantry candidates: `q0_current + (-1.0, -0.9, ..., +1.0)` m (21), clamped to the travel and
   de-duplicated; for each, `T_base_tool0 = inv(T_world_base(q0)) @ T_world_tcp @ inv(T_tool0_tcp)`.
   The gantry only translates the base, so the rotation is shared and the flange position is affine
   in q0: one vectorised closed-form solve covers all candidates (no Python loop over them).
2. all 8 closed-form families per candidate (`ur_ik`), singular families dropped; for every arm
   joint the representative `theta + 2 pi k` within its limits nearest the current value (the only
   one that can win: the joint distance is separable, the other terms are 2 pi-invariant).
3. filters (`IKFilters`): joint limits; wrist-centre clearance from the gantry plate
   `>= spec.safety.min_wrist_plate_clearance_m`; validity of the plate-elbow-wrist triangle (area
   above a floor, i.e. not collapsed / near-singular, and hanging below the plate's underside).
4. cost (`IKWeights`): `w_J * d_J + w_P / d_ee + w_A / A` with
   `d_J = sqrt(sum_i w_i (q_i - q_current_i)^2)` (w = 0.1 for the gantry, 1.0 for the arm joints),
   `d_ee` the wrist-plate distance [m] and `A` the triangle's area [m^2]. Solutions come back ranked
   by cost with each term and the Yoshikawa manipulability of the 6 x 7 Jacobian.

Geometry of the filters (all in the UR base frame, which moves rigidly with the plate): the *plate*
point is the gantry frame's origin (the centre of the plate's underside), its normal the gantry
frame's z axis; the *wrist centre* is the intersection of joints 5 and 6 (DH frame 5's origin, the
point the closed form decouples at); the *elbow* is joint 3's axis point (DH frame 2's origin, where
the forearm link starts). `clearance="euclidean"` (default) measures `d_ee = |wrist - plate|`, the
paper's "Euclidean distance between the wrist and gantry plate"; `"vertical"` measures the depth of
the wrist centre below the underside plane. The vertical distance is the same for every candidate of
a pose (the wrist centre is fixed in `world` by the TCP pose), so in that mode the filter accepts or
rejects a pose as a whole and `1/d_ee` does not rank its solutions.

Random arm seeds: the research solver also combined each gantry candidate with 8 random arm seeds
(168 candidates). A closed-form solver has no seed: for a fixed gantry position it returns the
complete solution set (the 8 families, each exactly), so a seed can only select among solutions the
enumeration already has; the 2 pi representatives are chosen optimally in step 2. Seeds would only
repeat work, so there are none: the candidates are 21 gantry positions x 8 families (<= 168).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.kinematics.ur_ik import DEFAULT_SINGULAR_TOL, N_FAMILIES, URAnalyticIK

__all__ = [
    "GantryIK",
    "IKResult",
    "IKBatchResult",
    "IKWeights",
    "IKFilters",
    "DEFAULT_GANTRY_OFFSETS_M",
]

_TAU = 2.0 * math.pi
DEFAULT_GANTRY_OFFSETS_M: tuple[float, ...] = tuple(round(0.1 * k, 10) for k in range(-10, 11))
"""Gantry candidates relative to the current position [m]: -1.0 .. +1.0 in 0.1 m steps."""


@dataclass(frozen=True)
class IKWeights:
    """Weights of the IK cost `joint * d_J + proximity / d_ee + area / A`.

    `joint_weights` are the per-joint w_i inside `d_J = sqrt(sum w_i dq_i^2)` ([gantry, j1..j6];
    dq in m for the gantry, rad for the arm).
    """

    joint_weights: tuple[float, ...] = (0.1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    joint: float = 1.0
    proximity: float = 1.0
    area: float = 1.0

    def __post_init__(self) -> None:
        if len(self.joint_weights) != 7:
            raise KinematicsError(
                f"IKWeights.joint_weights needs 7 values, got {len(self.joint_weights)}"
            )
        for name in ("joint", "proximity", "area"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise KinematicsError(f"IKWeights.{name} must be finite and >= 0, got {v}")
        if not all(math.isfinite(w) and w >= 0 for w in self.joint_weights):
            raise KinematicsError(f"IKWeights.joint_weights must be >= 0, got {self.joint_weights}")


@dataclass(frozen=True)
class IKFilters:
    """Which candidates are valid.

    Attributes:
        min_clearance_m: minimum wrist-plate distance `d_ee` [m]; None takes
            `spec.safety.min_wrist_plate_clearance_m`.
        clearance: "euclidean" (|wrist - plate|, the paper's) or "vertical" (depth below the plate).
        min_triangle_area_m2: floor on the plate-elbow-wrist triangle's area [m^2].
        triangle_below_plate: also require elbow and wrist centre below the plate's underside.
        singular_tol: closed-form singularity threshold (see `rapid.kinematics.ur_ik`).
    """

    min_clearance_m: float | None = None
    clearance: Literal["euclidean", "vertical"] = "euclidean"
    min_triangle_area_m2: float = 0.01
    triangle_below_plate: bool = True
    singular_tol: float = DEFAULT_SINGULAR_TOL

    def __post_init__(self) -> None:
        if self.clearance not in ("euclidean", "vertical"):
            raise KinematicsError(
                f"IKFilters.clearance must be 'euclidean' or 'vertical', got {self.clearance!r}"
            )
        if self.min_clearance_m is not None and not self.min_clearance_m > 0:
            raise KinematicsError(
                f"IKFilters.min_clearance_m must be > 0, got {self.min_clearance_m}"
            )
        if not self.min_triangle_area_m2 > 0:
            raise KinematicsError(
                f"IKFilters.min_triangle_area_m2 must be > 0, got {self.min_triangle_area_m2}"
            )


@dataclass(frozen=True)
class IKResult:
    """Ranked valid solutions for one TCP pose (n may be 0: unreachable or only singular).

    Attributes (all sorted by ascending `cost`):
        q: `(n, 7)` configurations [m, rad].
        cost: `(n,)` total cost.
        joint_distance: `(n,)` weighted joint distance d_J to `q_current` (unweighted by `joint`).
        proximity: `(n,)` 1 / d_ee [1/m].
        area_penalty: `(n,)` 1 / A [1/m^2].
        clearance_m: `(n,)` d_ee [m].
        triangle_area_m2: `(n,)` A [m^2].
        manipulability: `(n,)` Yoshikawa sqrt(det(J J^T)), J 6 x 7.
        family: `(n,)` closed-form family index 0..7 (see `rapid.kinematics.ur_ik`).
        candidates: number of (gantry position, family) pairs considered.
        gantry_candidates_m: the distinct gantry positions tried [m].
    """

    q: np.ndarray
    cost: np.ndarray
    joint_distance: np.ndarray
    proximity: np.ndarray
    area_penalty: np.ndarray
    clearance_m: np.ndarray
    triangle_area_m2: np.ndarray
    manipulability: np.ndarray
    family: np.ndarray
    candidates: int
    gantry_candidates_m: np.ndarray = field(repr=False)

    @property
    def best(self) -> np.ndarray | None:
        """The lowest-cost configuration `(7,)`, or None when there is no valid solution."""
        return self.q[0] if len(self.q) else None

    @property
    def terms(self) -> dict[str, np.ndarray]:
        """The cost terms by name (unweighted)."""
        return {
            "joint_distance": self.joint_distance,
            "proximity": self.proximity,
            "area_penalty": self.area_penalty,
        }

    def __len__(self) -> int:
        return len(self.q)

    def __bool__(self) -> bool:
        return len(self.q) > 0


@dataclass(frozen=True)
class IKBatchResult:
    """Solutions for N poses, padded to K = candidates per pose and sorted by cost per pose.

    Arrays have shape `(N, K, ...)`; entries at and beyond `n_valid[i]` are padding (cost = inf,
    q = NaN). `result(i)` gives the `IKResult` of pose i.
    """

    q: np.ndarray
    cost: np.ndarray
    joint_distance: np.ndarray
    proximity: np.ndarray
    area_penalty: np.ndarray
    clearance_m: np.ndarray
    triangle_area_m2: np.ndarray
    manipulability: np.ndarray
    family: np.ndarray
    n_valid: np.ndarray
    candidates: np.ndarray
    gantry_candidates_m: np.ndarray = field(repr=False)

    @property
    def found(self) -> np.ndarray:
        """`(N,)` bool: pose i has at least one valid solution."""
        return self.n_valid > 0

    @property
    def best(self) -> np.ndarray:
        """`(N, 7)` lowest-cost configurations; NaN rows where none was found."""
        return self.q[:, 0]

    def __len__(self) -> int:
        return len(self.n_valid)

    def result(self, i: int) -> IKResult:
        n = int(self.n_valid[i])
        g = self.gantry_candidates_m[i]
        return IKResult(
            q=self.q[i, :n],
            cost=self.cost[i, :n],
            joint_distance=self.joint_distance[i, :n],
            proximity=self.proximity[i, :n],
            area_penalty=self.area_penalty[i, :n],
            clearance_m=self.clearance_m[i, :n],
            triangle_area_m2=self.triangle_area_m2[i, :n],
            manipulability=self.manipulability[i, :n],
            family=self.family[i, :n],
            candidates=int(self.candidates[i]),
            gantry_candidates_m=np.unique(g[np.isfinite(g)]),
        )


def _check_pose(T: np.ndarray, name: str, batch: bool) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    want = "(N, 4, 4)" if batch else "(4, 4)"
    if (batch and (T.ndim != 3 or T.shape[1:] != (4, 4))) or (not batch and T.shape != (4, 4)):
        raise KinematicsError(f"{name} needs shape {want}, got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise KinematicsError(f"{name} contains NaN or inf")
    R = T[..., :3, :3]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    if np.any(err > 1e-6) or np.any(np.abs(np.linalg.det(R) - 1.0) > 1e-6):
        bad = int(np.argmax(err)) if batch else None
        where = f"{name}[{bad}]" if batch else name
        raise KinematicsError(
            f"{where}: rotation part is not orthonormal (|R^T R - I| = {err.max():.2e})"
        )
    if np.any(np.abs(T[..., 3, :] - (0.0, 0.0, 0.0, 1.0)) > 1e-9):
        raise KinematicsError(f"{name}: last row must be [0, 0, 0, 1]")
    return T


class GantryIK:
    """Closed-form 7-DoF IK of the cell (see the module docstring).

    Args:
        spec: the cell.
        weights: cost weights (default: the paper's).
        filters: validity filters (default: the paper's, clearance from the spec).
        gantry_offsets_m: candidate offsets from the current gantry position [m].
    """

    def __init__(
        self,
        spec: CellSpec,
        weights: IKWeights | None = None,
        filters: IKFilters | None = None,
        gantry_offsets_m: tuple[float, ...] | np.ndarray = DEFAULT_GANTRY_OFFSETS_M,
    ):
        self.spec = spec
        self.weights = weights or IKWeights()
        self.filters = filters or IKFilters()
        offsets = np.asarray(gantry_offsets_m, dtype=float).reshape(-1)
        if offsets.size == 0 or not np.all(np.isfinite(offsets)):
            raise KinematicsError("gantry_offsets_m needs at least one finite offset")
        self.gantry_offsets_m = np.sort(offsets)
        self.min_clearance_m = (
            self.filters.min_clearance_m
            if self.filters.min_clearance_m is not None
            else spec.safety.min_wrist_plate_clearance_m
        )
        self.core = URAnalyticIK(spec.arm, singular_tol=self.filters.singular_tol)
        self.q_lower, self.q_upper = spec.q_lower, spec.q_upper
        self._w = np.asarray(self.weights.joint_weights, dtype=float)
        # fixed transforms: T_world_base(q0) = T_world_base0 translated by q0 * axis_world
        T_wb0 = spec.T_world_gantry(0.0) @ spec.T_gantry_urbase()
        axis_world = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
        self._R_bw = T_wb0[:3, :3].T.copy()
        self._p_wb0 = T_wb0[:3, 3].copy()
        self._axis_base = self._R_bw @ axis_world  # gantry direction in the base frame
        T_tool0_tcp = spec.T_tool0_tcp()
        self._R_tcp_tool0 = T_tool0_tcp[:3, :3].T.copy()
        self._p_tcp_tool0 = -self._R_tcp_tool0 @ T_tool0_tcp[:3, 3]
        T_bg = np.linalg.inv(spec.T_gantry_urbase())
        self._plate_b = T_bg[:3, 3].copy()  # plate underside centre in the base frame
        self._up_b = T_bg[:3, 2].copy()  # plate normal (gantry z) in the base frame

    # ---- public --------------------------------------------------------------------------------
    def gantry_candidates(self, q0_current: float) -> np.ndarray:
        """The distinct gantry positions tried from `q0_current` [m], clamped to the travel."""
        c = np.clip(q0_current + self.gantry_offsets_m, self.q_lower[0], self.q_upper[0])
        return np.unique(c)

    def solve(self, T_world_tcp: np.ndarray, q_current: np.ndarray) -> IKResult:
        """Ranked valid 7-DoF solutions for one TCP pose in `world` (empty when none)."""
        T = _check_pose(T_world_tcp, "T_world_tcp", batch=False)
        qc = self._check_q(q_current, 1)[0]
        g = self.gantry_candidates(qc[0])
        R_b, p_b = self._base_tool0(T[None])
        p = p_b[0][None, :] - g[:, None] * self._axis_base  # (G, 3)
        out = self._enumerate(R_b[0], p, g, qc)
        return self._single(out, len(g), g)

    def solve_batch(self, T_world_tcp: np.ndarray, q_current: np.ndarray) -> IKBatchResult:
        """`solve` for N poses at once: `T_world_tcp` `(N, 4, 4)`, `q_current` `(7,)` or `(N, 7)`."""
        T = _check_pose(T_world_tcp, "T_world_tcp", batch=True)
        n = T.shape[0]
        qc = self._check_q(q_current, n)
        G = len(self.gantry_offsets_m)
        g = np.clip(qc[:, :1] + self.gantry_offsets_m, self.q_lower[0], self.q_upper[0])  # (N,G)
        dup = np.zeros_like(g, dtype=bool)
        dup[:, 1:] = g[:, 1:] == g[:, :-1]
        R_b, p_b = self._base_tool0(T)
        p = p_b[:, None, :] - g[..., None] * self._axis_base  # (N, G, 3)
        R_rep = np.repeat(R_b, G, axis=0)
        out = self._enumerate(
            R_rep, p.reshape(-1, 3), g.reshape(-1), np.repeat(qc, G, axis=0), dup.reshape(-1)
        )
        K = G * N_FAMILIES
        ok = out["valid"].reshape(n, K)
        cost = np.where(ok, out["cost"].reshape(n, K), np.inf)
        order = np.argsort(cost, axis=1, kind="stable")
        rows = np.arange(n)[:, None]

        def take(a: np.ndarray, fill: float) -> np.ndarray:
            a = a.reshape(n, K, *a.shape[1:])
            mask = ok.reshape(n, K, *([1] * (a.ndim - 2)))
            a = np.where(mask, a, fill)
            return a[rows, order]

        mu = np.full(n * K, np.nan)
        flat_ok = out["valid"].reshape(-1)
        if flat_ok.any():
            mu[flat_ok] = self._manipulability(out, flat_ok)
        gc = np.where(dup, np.nan, g)
        return IKBatchResult(
            q=take(out["q"], np.nan),
            cost=cost[rows, order],
            joint_distance=take(out["joint_distance"], np.inf),
            proximity=take(out["proximity"], np.inf),
            area_penalty=take(out["area_penalty"], np.inf),
            clearance_m=take(out["clearance_m"], np.nan),
            triangle_area_m2=take(out["triangle_area_m2"], np.nan),
            manipulability=take(mu, np.nan),
            family=take(out["family"], -1).astype(int),
            n_valid=ok.sum(axis=1),
            candidates=(~dup).sum(axis=1) * N_FAMILIES,
            gantry_candidates_m=gc,
        )

    # ---- internals -----------------------------------------------------------------------------
    def _check_q(self, q: np.ndarray, n: int) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape == (7,):
            q = np.broadcast_to(q, (n, 7))
        if q.shape != (n, 7):
            raise KinematicsError(f"q_current needs shape (7,) or ({n}, 7), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise KinematicsError("q_current contains NaN or inf")
        return q

    def _base_tool0(self, T_world_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`R_base_tool0 (N,3,3)` and the flange position `p (N,3)` at q0 = 0."""
        R_wt = T_world_tcp[:, :3, :3]
        p_wt = T_world_tcp[:, :3, 3]
        R_w_tool0 = R_wt @ self._R_tcp_tool0
        p_w_tool0 = p_wt + R_wt @ self._p_tcp_tool0
        R_b = self._R_bw @ R_w_tool0
        p_b = (p_w_tool0 - self._p_wb0) @ self._R_bw.T
        return R_b, p_b

    def _enumerate(
        self,
        R_b: np.ndarray,
        p_b: np.ndarray,
        g: np.ndarray,
        q_cur: np.ndarray,
        skip: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """All (candidate, family) pairs, flattened to M = len(g) * 8 rows."""
        m = len(g)
        core = self.core
        q_arm, valid = core.solve_components(R_b, p_b)  # (m, 8, 6), (m, 8)
        q_arm = q_arm.reshape(-1, 6)
        valid = valid.reshape(-1)
        qc_rows = q_cur if q_cur.ndim == 1 else np.repeat(q_cur, N_FAMILIES, axis=0)
        qc_arm = qc_rows[..., 1:]
        # nearest 2 pi representative within limits
        lo, hi = self.q_lower[1:], self.q_upper[1:]
        k = np.round((qc_arm - q_arm) * (1.0 / _TAU))
        r = q_arm + _TAU * k
        r = np.where(r > hi, r - _TAU, r)
        r = np.where(r < lo, r + _TAU, r)
        in_lim = ((r >= lo) & (r <= hi)).all(axis=1)
        q0 = np.repeat(g, N_FAMILIES)
        # geometry in the base frame
        wrist = p_b - core.d6 * (R_b[..., :, 2] if R_b.ndim == 3 else R_b[:, 2])  # (m, 3)
        wrist = np.repeat(wrist, N_FAMILIES, axis=0)
        t1, t2 = q_arm[:, 0], q_arm[:, 1]
        c2a = core.a2 * np.cos(t2)
        elbow = np.stack([c2a * np.cos(t1), c2a * np.sin(t1), core.d1 + core.a2 * np.sin(t2)], 1)
        u = elbow - self._plate_b
        v = wrist - self._plate_b
        area = 0.5 * np.linalg.norm(np.cross(u, v), axis=1)
        if self.filters.clearance == "euclidean":
            d_ee = np.linalg.norm(v, axis=1)
        else:
            d_ee = -(v @ self._up_b)
        ok = valid & in_lim & (d_ee >= self.min_clearance_m)
        ok &= area >= self.filters.min_triangle_area_m2
        if self.filters.triangle_below_plate:
            ok &= (u @ self._up_b < 0.0) & (v @ self._up_b < 0.0)
        if skip is not None:
            ok &= ~np.repeat(skip, N_FAMILIES)
        dq_arm = r - qc_arm
        dq0 = q0 - qc_rows[..., 0]
        w = self._w
        dj = np.sqrt(w[0] * dq0 * dq0 + (dq_arm * dq_arm) @ w[1:])
        with np.errstate(divide="ignore"):
            prox = 1.0 / d_ee
            pa = 1.0 / area
        W = self.weights
        cost = W.joint * dj + W.proximity * prox + W.area * pa
        q = np.empty((m * N_FAMILIES, 7))
        q[:, 0] = q0
        q[:, 1:] = r
        return {
            "q": q,
            "valid": ok,
            "cost": cost,
            "joint_distance": dj,
            "proximity": prox,
            "area_penalty": pa,
            "clearance_m": d_ee,
            "triangle_area_m2": area,
            "family": np.tile(np.arange(N_FAMILIES), m),
            "p_tool0": np.repeat(p_b, N_FAMILIES, axis=0),
            "wrist": wrist,
            "elbow": elbow,
            "R_b": R_b,
        }

    def _single(self, out: dict[str, np.ndarray], G: int, g: np.ndarray) -> IKResult:
        ok = out["valid"]
        idx = np.flatnonzero(ok)
        if idx.size:
            idx = idx[np.argsort(out["cost"][idx], kind="stable")]
        mu = self._manipulability(out, idx) if idx.size else np.empty(0)
        return IKResult(
            q=out["q"][idx],
            cost=out["cost"][idx],
            joint_distance=out["joint_distance"][idx],
            proximity=out["proximity"][idx],
            area_penalty=out["area_penalty"][idx],
            clearance_m=out["clearance_m"][idx],
            triangle_area_m2=out["triangle_area_m2"][idx],
            manipulability=mu,
            family=out["family"][idx],
            candidates=G * N_FAMILIES,
            gantry_candidates_m=g,
        )

    def _manipulability(self, out: dict[str, np.ndarray], sel: np.ndarray) -> np.ndarray:
        """Yoshikawa index of the selected rows, from the closed form's own geometry (base frame,
        reference point the flange; see `rapid.kinematics.jacobian` for why that is exact)."""
        core = self.core
        q = out["q"][sel]
        n = len(q)
        t1, t2, t3 = q[:, 1], q[:, 2], q[:, 3]
        t234 = t2 + t3 + q[:, 4]
        c1, s1 = np.cos(t1), np.sin(t1)
        c23, s23 = np.cos(t2 + t3), np.sin(t2 + t3)
        s234, c234 = np.sin(t234), np.cos(t234)
        R_b = out["R_b"]
        if R_b.ndim == 2:
            z6 = np.broadcast_to(R_b[:, 2], (n, 3))
        else:
            z6 = np.repeat(R_b[:, :, 2], N_FAMILIES, axis=0)[sel]
        pe = out["p_tool0"][sel]
        elbow = out["elbow"][sel]
        zero, one = np.zeros(n), np.ones(n)
        z1 = np.stack([s1, -c1, zero], axis=1)
        p3 = elbow + core.a3 * np.stack([c1 * c23, s1 * c23, s23], axis=1)
        p4 = p3 + core.d4 * z1
        z4 = np.stack([c1 * s234, s1 * s234, -c234], axis=1)
        zs = np.stack([np.stack([zero, zero, one], 1), z1, z1, z1, z4, z6], axis=1)  # (n, 6, 3)
        ps = np.stack(
            [
                np.zeros((n, 3)),
                np.stack([zero, zero, core.d1 * one], 1),
                elbow,
                p3,
                p4,
                out["wrist"][sel],
            ],
            axis=1,
        )
        J = np.empty((n, 6, 7))
        J[:, :3, 0] = self._axis_base
        J[:, 3:, 0] = 0.0
        J[:, :3, 1:] = np.swapaxes(np.cross(zs, pe[:, None, :] - ps), 1, 2)
        J[:, 3:, 1:] = np.swapaxes(zs, 1, 2)
        det = np.linalg.det(J @ np.swapaxes(J, 1, 2))
        return np.sqrt(np.maximum(det, 0.0))
