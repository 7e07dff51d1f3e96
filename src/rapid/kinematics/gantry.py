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

Backends (`GantryIK(..., backend=)`, the one in use is `GantryIK.backend`): the numpy path
vectorises the candidates and families as arrays; for one pose that is about a hundred small
array operations whose call overhead, not their arithmetic, sets the time (a few hundred us, more
than an iterative C++ solver spends on one seed). The compiled path (`rapid.kinematics.compiled`,
numba, the default when numba imports) runs the same enumeration as scalar loops in one native
call, skips the angles of families the geometric filters already reject, and is an order of
magnitude faster, which is what lets planners call the IK in their inner loops. Both compute the
same formulas (the closed form's `atan2` of the same arguments; the compiled path takes sines and
cosines from those arguments instead of calling `sin`/`cos` on the angles), so they return the same
families in the same order with every field equal to rounding (~1e-13; checked over thousands of
poses by the tests). The compiled kernels compile on their first call (seconds) and are cached on
disk, so later processes load them in milliseconds. `solve_batch` has a compiled loop over poses
too; `evaluate` is numpy in both, being the independent check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.kinematics.jacobian import ur_gantry_manipulability
from rapid.kinematics.ur_ik import (
    DEFAULT_SINGULAR_TOL,
    N_FAMILIES,
    URAnalyticIK,
    compiled_kernels,
)

__all__ = [
    "GantryIK",
    "IKResult",
    "IKBatchResult",
    "IKWeights",
    "IKFilters",
    "DEFAULT_GANTRY_OFFSETS_M",
]

_TAU = 2.0 * math.pi
_VALUE_FIELDS = (
    "cost",
    "joint_distance",
    "proximity",
    "area_penalty",
    "clearance_m",
    "triangle_area_m2",
    "manipulability",
)
"""The result fields the compiled kernels return as rows of one value block, in its order."""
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


_ORTHO_TOL = 1e-6


def _check_pose(T: np.ndarray, name: str, batch: bool) -> np.ndarray:
    """Shape, finiteness and rigidity of pose(s); `KinematicsError` naming the pose at fault."""
    T = np.asarray(T, dtype=float)
    want = "(N, 4, 4)" if batch else "(4, 4)"
    if (batch and (T.ndim != 3 or T.shape[1:] != (4, 4))) or (not batch and T.shape != (4, 4)):
        raise KinematicsError(f"{name} needs shape {want}, got {T.shape}")
    if batch:
        if not np.all(np.isfinite(T)):
            bad = int(np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))[0])
            raise KinematicsError(f"{name}[{bad}] contains NaN or inf")
        R = T[:, :3, :3]
        err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
        err = np.maximum(err, np.abs(np.linalg.det(R) - 1.0))
        err = np.maximum(err, np.abs(T[:, 3, :] - (0.0, 0.0, 0.0, 1.0)).max(axis=1))
        if np.any(err > _ORTHO_TOL):
            bad = int(np.argmax(err))
            raise KinematicsError(
                f"{name}[{bad}] is not a rigid transform (rotation not orthonormal or last row "
                f"not [0, 0, 0, 1]; error {err[bad]:.2e})"
            )
        return T
    (a, b, c, x), (d, e, f, y), (g, h, i, z), last = T.tolist()
    if not math.isfinite(a + b + c + d + e + f + g + h + i + x + y + z + sum(last)):
        raise KinematicsError(f"{name} contains NaN or inf")
    # columns unit and orthogonal, right-handed (det = +1), last row [0, 0, 0, 1]
    err = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
        abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1.0),
        abs(last[0]) + abs(last[1]) + abs(last[2]) + abs(last[3] - 1.0),
    )
    if err > _ORTHO_TOL:
        raise KinematicsError(
            f"{name} is not a rigid transform (rotation not orthonormal or last row not "
            f"[0, 0, 0, 1]; error {err:.2e})"
        )
    return T


class GantryIK:
    """Closed-form 7-DoF IK of the cell (see the module docstring).

    Args:
        spec: the cell.
        weights: cost weights (default: the paper's).
        filters: validity filters (default: the paper's, clearance from the spec).
        gantry_offsets_m: candidate offsets from the current gantry position [m].
        backend: "compiled" (numba kernels, `rapid.kinematics.compiled`; `KinematicsError` when
            numba is missing), "numpy", or "auto" (compiled when numba imports, else numpy). Both
            give the same solutions (see the module docstring); the one in use is `self.backend`.
    """

    def __init__(
        self,
        spec: CellSpec,
        weights: IKWeights | None = None,
        filters: IKFilters | None = None,
        gantry_offsets_m: tuple[float, ...] | np.ndarray = DEFAULT_GANTRY_OFFSETS_M,
        backend: Literal["auto", "compiled", "numpy"] = "auto",
    ):
        self.spec = spec
        self.weights = weights or IKWeights()
        self.filters = filters or IKFilters()
        offsets = np.asarray(gantry_offsets_m, dtype=float).reshape(-1)
        if offsets.size == 0 or not np.all(np.isfinite(offsets)):
            raise KinematicsError("gantry_offsets_m needs at least one finite offset")
        self.gantry_offsets_m = np.unique(offsets)
        self.min_clearance_m = (
            self.filters.min_clearance_m
            if self.filters.min_clearance_m is not None
            else spec.safety.min_wrist_plate_clearance_m
        )
        compiled = compiled_kernels(backend)  # None: the numpy backend (numba not imported)
        self.core = URAnalyticIK(
            spec.arm,
            singular_tol=self.filters.singular_tol,
            backend="numpy" if compiled is None else "compiled",
        )
        self.q_lower, self.q_upper = spec.q_lower, spec.q_upper
        self._travel = (float(self.q_lower[0]), float(self.q_upper[0]))
        self._off_range = (float(self.gantry_offsets_m[0]), float(self.gantry_offsets_m[-1]))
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
        # single-pose path: p_base_tool0 = A @ p_world_tcp + B @ (R_world_tcp flattened) + c
        self._R_b_tcp = self._R_bw  # R_base_tool0 = R_bw @ R_wt @ R_tcp_tool0
        T_bg = np.linalg.inv(spec.T_gantry_urbase())
        self._plate_b = tuple(float(v) for v in T_bg[:3, 3])  # plate centre, base frame
        self._up_b = tuple(float(v) for v in T_bg[:3, 2])  # plate normal (gantry z), base frame
        arm = self.core
        self._manip_dh = (arm.d1, arm.a2, arm.a3, arm.d4, arm.d5)
        self._solve_one = self._solve_many = None  # the compiled kernels, when in use
        self.backend: Literal["compiled", "numpy"] = self._use_compiled(compiled)

    # ---- public --------------------------------------------------------------------------------
    def gantry_candidates(self, q0_current: float) -> np.ndarray:
        """The distinct gantry positions tried from `q0_current` [m], clamped to the travel."""
        lo, hi = self._travel
        c = q0_current + self.gantry_offsets_m
        if lo <= q0_current + self._off_range[0] and q0_current + self._off_range[1] <= hi:
            return c
        c = np.clip(c, lo, hi)
        return c[np.concatenate(([True], c[1:] != c[:-1]))]

    def solve(self, T_world_tcp: np.ndarray, q_current: np.ndarray) -> IKResult:
        """Ranked valid 7-DoF solutions for one TCP pose in `world` (empty when none).

        Args:
            T_world_tcp: `(4, 4)` goal of the socket tip (`tcp` frame) in `world` [m].
            q_current: `(7,)` current configuration [m, rad]; the joint distance is measured from
                it and the gantry candidates are centred on `q_current[0]`.
        """
        if self._solve_one is not None:
            return self._solve_compiled(T_world_tcp, q_current)
        return self._solve_numpy(T_world_tcp, q_current)

    def _solve_numpy(self, T_world_tcp: np.ndarray, q_current: np.ndarray) -> IKResult:
        T = _check_pose(T_world_tcp, "T_world_tcp", batch=False)
        qc = self._check_q(q_current, 1)[0]
        g = self.gantry_candidates(float(qc[0]))
        R_wt, p_wt = T[:3, :3], T[:3, 3]
        R_b = self._R_bw @ R_wt @ self._R_tcp_tool0
        p_b = self._R_bw @ (p_wt + R_wt @ self._p_tcp_tool0 - self._p_wb0)
        p = p_b - g[:, None] * self._axis_base  # (G, 3)
        e = self._enumerate(R_b, p, g, qc)
        ok = e["ok"].ravel()
        idx = np.flatnonzero(ok)
        if idx.size > 1:
            idx = idx[np.argsort(e["cost"].ravel()[idx], kind="stable")]
        m = len(g)
        r = e["q_arm"].reshape(-1, 6)[idx]
        q = np.empty((idx.size, 7))
        q[:, 0] = g[idx >> 3]
        q[:, 1:] = r
        d_ee = np.broadcast_to(e["d_ee"], (m, N_FAMILIES)).ravel()[idx]
        area = e["area"].ravel()[idx]
        with np.errstate(divide="ignore"):
            return IKResult(
                q=q,
                cost=e["cost"].ravel()[idx],
                joint_distance=e["dj"].ravel()[idx],
                proximity=1.0 / d_ee,
                area_penalty=1.0 / area,
                clearance_m=d_ee,
                triangle_area_m2=area,
                manipulability=self._manipulability(r),
                family=idx & 7,
                candidates=m * N_FAMILIES,
                gantry_candidates_m=g,
            )

    def solve_batch(
        self, T_world_tcp: np.ndarray, q_current: np.ndarray, chunk: int = 32
    ) -> IKBatchResult:
        """`solve` for N poses at once: `T_world_tcp` `(N, 4, 4)`, `q_current` `(7,)` or `(N, 7)`.

        numpy backend: vectorised over poses, candidates and families together (no Python loop
        over poses or candidates); poses go through in chunks of `chunk` so the temporaries stay
        in cache. Compiled backend: one kernel call loops over the poses (`chunk` is only
        validated). Both give the same arrays (padding included).
        """
        T = _check_pose(T_world_tcp, "T_world_tcp", batch=True)
        n = T.shape[0]
        qc = self._check_q(q_current, n)
        if chunk < 1:
            raise KinematicsError(f"chunk must be >= 1, got {chunk}")
        if self._solve_many is not None:
            return self._batch_compiled(T, qc)
        parts = [self._batch(T[s : s + chunk], qc[s : s + chunk]) for s in range(0, n, chunk)]
        if len(parts) == 1:
            return parts[0]
        fields = {
            k: np.concatenate([getattr(p, k) for p in parts])
            for k in IKBatchResult.__dataclass_fields__
        }
        return IKBatchResult(**fields)

    def _batch(self, T: np.ndarray, qc: np.ndarray) -> IKBatchResult:
        n = T.shape[0]
        G = len(self.gantry_offsets_m)
        K = G * N_FAMILIES
        lo, hi = self._travel
        g = np.clip(qc[:, :1] + self.gantry_offsets_m, lo, hi)  # (N, G)
        dup = np.zeros_like(g, dtype=bool)
        dup[:, 1:] = g[:, 1:] == g[:, :-1]
        R_b, p_b = self._base_tool0(T)
        p = (p_b[:, None, :] - g[..., None] * self._axis_base).reshape(-1, 3)
        e = self._enumerate(
            np.repeat(R_b, G, axis=0),
            p,
            g.reshape(-1),
            np.repeat(qc, G, axis=0)[:, None, :],
            dup.reshape(-1, 1),
        )
        ok = e["ok"].reshape(n, K)
        cost = np.where(ok, e["cost"].reshape(n, K), np.inf)
        order = np.argsort(cost, axis=1, kind="stable")
        rows = np.arange(n)[:, None]
        oks = ok[rows, order]

        def take(a: np.ndarray, fill: float) -> np.ndarray:
            a = np.broadcast_to(a, (n * G, N_FAMILIES)).reshape(n, K)[rows, order]
            return np.where(oks, a, fill)

        q = np.empty((n, K, 7))
        q[..., 0] = np.repeat(g, N_FAMILIES, axis=1)[rows, order]
        q[..., 1:] = e["q_arm"].reshape(n, K, 6)[rows, order]
        q[~oks] = np.nan
        mu = np.full((n, K), np.nan)
        if oks.any():
            mu[oks] = self._manipulability(q[oks][:, 1:])
        d_ee = take(e["d_ee"], np.nan)
        area = take(e["area"], np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            prox = np.where(oks, 1.0 / d_ee, np.inf)
            pa = np.where(oks, 1.0 / area, np.inf)
        return IKBatchResult(
            q=q,
            cost=cost[rows, order],
            joint_distance=take(e["dj"], np.inf),
            proximity=prox,
            area_penalty=pa,
            clearance_m=d_ee,
            triangle_area_m2=area,
            manipulability=mu,
            family=np.where(oks, order & 7, -1),
            n_valid=ok.sum(axis=1),
            candidates=(~dup).sum(axis=1) * N_FAMILIES,
            gantry_candidates_m=np.where(dup, np.nan, g),
        )

    def evaluate(self, q: np.ndarray, q_current: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Filters and cost terms of arbitrary configuration(s) `q` `(..., 7)`, from the full FK.

        Independent of the enumeration's own geometry (it works on `forward_kinematics` frames in
        `world`), so it also checks an iterative solver's answer by the same rules. Returns arrays
        `within_limits`, `clearance_m`, `triangle_area_m2`, `below_plate`, `valid` (all filters),
        `manipulability` and, with `q_current`, `joint_distance` and `cost`.
        """
        from rapid.kinematics.fk import check_q, forward_kinematics

        q = check_q(q)
        f = forward_kinematics(self.spec, q)
        plate = f["gantry"][..., :3, 3]
        up = f["gantry"][..., :3, 2]
        u = f["link2"][..., :3, 3] - plate  # elbow (joint 3's axis point)
        v = f["link5"][..., :3, 3] - plate  # wrist centre (joints 5 and 6 intersect)
        area = 0.5 * np.linalg.norm(np.cross(u, v), axis=-1)
        if self.filters.clearance == "euclidean":
            d_ee = np.linalg.norm(v, axis=-1)
        else:
            d_ee = -np.sum(v * up, axis=-1)
        below = (np.sum(u * up, axis=-1) < 0) & (np.sum(v * up, axis=-1) < 0)
        lim = np.all((q >= self.q_lower) & (q <= self.q_upper), axis=-1)
        # singularity measures of the closed form: shoulder, wrist, elbow
        arm = q[..., 1:]
        t234 = arm[..., 1] + arm[..., 2] + arm[..., 3]
        c = self.core
        x5 = (
            c.a2 * np.cos(arm[..., 1])
            + c.a3 * np.cos(arm[..., 1] + arm[..., 2])
            + c.d5 * np.sin(t234)
        )
        tol = self.filters.singular_tol
        regular = (
            (np.abs(x5) >= tol)
            & (np.abs(np.sin(arm[..., 4])) >= tol)
            & (np.abs(np.sin(arm[..., 2])) >= tol)
        )
        valid = lim & regular & (d_ee >= self.min_clearance_m)
        valid &= area >= self.filters.min_triangle_area_m2
        if self.filters.triangle_below_plate:
            valid &= below
        out = {
            "within_limits": lim,
            "regular": regular,
            "clearance_m": d_ee,
            "triangle_area_m2": area,
            "below_plate": below,
            "valid": valid,
            "manipulability": self._manipulability(arm),
        }
        if q_current is not None:
            dq = q - np.asarray(q_current, dtype=float)
            dj = np.sqrt(np.sum(self._w * dq * dq, axis=-1))
            W = self.weights
            with np.errstate(divide="ignore"):
                out["joint_distance"] = dj
                out["cost"] = W.joint * dj + W.proximity / d_ee + W.area / area
        return out

    def is_valid(self, q: np.ndarray) -> bool:
        """Whether one configuration `(7,)` passes every filter (see `evaluate`)."""
        return bool(self.evaluate(np.asarray(q, dtype=float).reshape(7))["valid"])

    # ---- internals -----------------------------------------------------------------------------
    def _use_compiled(self, compiled) -> Literal["compiled", "numpy"]:
        """Pack the kernels' parameters when `compiled` (the module) is given."""
        if compiled is None:
            return "numpy"
        W = self.weights
        self._params = compiled.pack_params(
            dh=(self.core.d1, self.core.a2, self.core.a3, self.core.d4, self.core.d5, self.core.d6),
            c3_off=self.core._c3_off,
            k_c3=self.core._k_c3,
            singular_tol=self.core.singular_tol,
            q_lower=self.q_lower,
            q_upper=self.q_upper,
            joint_weights=self._w,
            cost_weights=(W.joint, W.proximity, W.area),
            plate_b=self._plate_b,
            up_b=self._up_b,
            min_clearance_m=self.min_clearance_m,
            min_triangle_area_m2=self.filters.min_triangle_area_m2,
            vertical=self.filters.clearance == "vertical",
            below_plate=self.filters.triangle_below_plate,
            axis_base=self._axis_base,
            R_bw=self._R_bw,
            p_wb0=self._p_wb0,
            R_tcp_tool0=self._R_tcp_tool0,
            p_tcp_tool0=self._p_tcp_tool0,
            travel=self._travel,
            off_range=self._off_range,
            ortho_tol=_ORTHO_TOL,
        )
        self._solve_one, self._solve_many = compiled.solve_one, compiled.solve_many
        return "compiled"

    def _solve_compiled(self, T_world_tcp: np.ndarray, q_current: np.ndarray) -> IKResult:
        """`solve` in one kernel call; input errors raise the numpy path's messages."""
        T = np.ascontiguousarray(T_world_tcp, dtype=float)
        qc = np.ascontiguousarray(q_current, dtype=float)
        # numba types read-only arrays apart: a copy keeps the one compiled specialisation
        if not T.flags.writeable:
            T = T.copy()
        if not qc.flags.writeable:
            qc = qc.copy()
        if T.shape != (4, 4):
            _check_pose(T, "T_world_tcp", batch=False)  # raises
        if qc.shape != (7,):
            qc = self._check_q(qc, 1)[0]  # (1, 7) is accepted, anything else raises
        status, q, v, fam, g = self._solve_one(T, qc, self.gantry_offsets_m, self._params)
        if status:
            _check_pose(T, "T_world_tcp", batch=False)
            self._check_q(qc, 1)
            return self._solve_numpy(T, qc)  # not reached: the checks above raise
        r = object.__new__(IKResult)  # the frozen dataclass without its per-field setattr
        r.__dict__.update(
            q=q,
            **dict(zip(_VALUE_FIELDS, v, strict=True)),
            family=fam,
            candidates=8 * len(g),
            gantry_candidates_m=g,
        )
        return r

    def _batch_compiled(self, T: np.ndarray, qc: np.ndarray) -> IKBatchResult:
        R_b, p_b = self._base_tool0(T)  # fresh arrays; qc may be a read-only broadcast view
        q, v, fam, n_valid, cand, g = self._solve_many(
            np.ascontiguousarray(R_b),
            np.ascontiguousarray(p_b),
            np.array(qc, dtype=float, order="C"),
            self.gantry_offsets_m,
            self._params,
        )
        return IKBatchResult(
            q=q,
            **dict(zip(_VALUE_FIELDS, v, strict=True)),
            family=fam,
            n_valid=n_valid,
            candidates=cand,
            gantry_candidates_m=g,
        )

    def _check_q(self, q: np.ndarray, n: int) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape == (7,):
            q = q[None] if n == 1 else np.broadcast_to(q, (n, 7))
        if q.shape != (n, 7):
            raise KinematicsError(f"q_current needs shape (7,) or ({n}, 7), got {q.shape}")
        if not np.isfinite(q).all():
            raise KinematicsError("q_current contains NaN or inf")
        return q

    def _base_tool0(self, T_world_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`R_base_tool0 (N,3,3)` and the flange position `p (N,3)` at q0 = 0."""
        R_wt = T_world_tcp[:, :3, :3]
        p_wt = T_world_tcp[:, :3, 3]
        R_b = self._R_bw @ R_wt @ self._R_tcp_tool0
        p_w_tool0 = p_wt + R_wt @ self._p_tcp_tool0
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
        """All (candidate, family) pairs for M = len(g) candidates: arrays `(M, 8[, 6])`.

        `q_cur` is `(7,)` (one pose) or `(M, 1, 7)`; `skip` `(M, 1)` masks duplicate candidates.
        """
        core = self.core
        q_arm, valid = core.solve_components(R_b, p_b)  # (M, 8, 6), (M, 8)
        qc_arm = q_cur[..., 1:]
        # nearest 2 pi representative within limits (only the elbow has a range below 4 pi)
        lo, hi = self.q_lower[1:], self.q_upper[1:]
        r = q_arm + _TAU * np.rint((qc_arm - q_arm) * (1.0 / _TAU))
        r = np.where(r > hi, r - _TAU, r)
        r = np.where(r < lo, r + _TAU, r)
        ok = valid & ((r >= lo) & (r <= hi)).all(axis=2)
        # geometry in the base frame: plate P, elbow E (M, 8), wrist centre W (M, 1)
        px_, py_, pz_ = self._plate_b
        ux_, uy_, uz_ = self._up_b
        d6 = core.d6
        if R_b.ndim == 2:
            z6x, z6y, z6z = R_b[0, 2], R_b[1, 2], R_b[2, 2]
        else:
            z6x, z6y, z6z = R_b[:, 0, 2:3], R_b[:, 1, 2:3], R_b[:, 2, 2:3]
        vx = p_b[:, 0:1] - d6 * z6x - px_
        vy = p_b[:, 1:2] - d6 * z6y - py_
        vz = p_b[:, 2:3] - d6 * z6z - pz_
        t1, t2 = q_arm[..., 0], q_arm[..., 1]
        c2a = core.a2 * np.cos(t2)
        ex = c2a * np.cos(t1) - px_
        ey = c2a * np.sin(t1) - py_
        ez = (core.d1 - pz_) + core.a2 * np.sin(t2)
        cx = ey * vz - ez * vy
        cy = ez * vx - ex * vz
        cz = ex * vy - ey * vx
        area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
        if self.filters.clearance == "euclidean":
            d_ee = np.sqrt(vx * vx + vy * vy + vz * vz)
        else:
            d_ee = -(vx * ux_ + vy * uy_ + vz * uz_)
        ok &= d_ee >= self.min_clearance_m
        ok &= area >= self.filters.min_triangle_area_m2
        if self.filters.triangle_below_plate:
            ok &= (ex * ux_ + ey * uy_ + ez * uz_ < 0.0) & (vx * ux_ + vy * uy_ + vz * uz_ < 0.0)
        if skip is not None:
            ok &= ~skip
        # cost
        w = self._w
        dq = r - qc_arm
        dq0 = g[:, None] - q_cur[..., 0]
        dj = np.sqrt(w[0] * dq0 * dq0 + (dq * dq) @ w[1:])
        W = self.weights
        with np.errstate(divide="ignore"):
            cost = W.joint * dj + W.proximity / d_ee + W.area / area
        return {"q_arm": r, "ok": ok, "cost": cost, "dj": dj, "d_ee": d_ee, "area": area}

    def _manipulability(self, q_arm: np.ndarray) -> np.ndarray:
        """Yoshikawa index of the 6 x 7 Jacobian for arm angles `(n, 6)` (closed form)."""
        return ur_gantry_manipulability(q_arm, self._axis_base, self._manip_dh)
