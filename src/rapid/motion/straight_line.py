"""The legible motion planned directly: the TCP on a Cartesian straight line.

Position interpolated linearly and orientation slerped from the start pose (FK of `q_start`) to
the goal pose, at most `step_m` / `step_rad` apart. Each waypoint is solved with the closed-form UR
IK (`rapid.kinematics.URAnalyticIK`) in the start configuration's family (shoulder / wrist /
elbow branch), with the 2 pi representative nearest the previous waypoint, so the arm never
changes branch. The gantry follows a continuous profile; three are tried in turn:

1. `follow`: the gantry tracks the TCP's displacement along the rail (clamped to the travel), so
   the arm keeps its shape;
2. `ik`: linear from the start to the gantry position of the goal IK solutions (`GantryIK`,
   ranked by its cost) in the same family;
3. `fixed`: the gantry stays where it is.

A profile is rejected when a waypoint has no solution in the family (out of reach, singular), when
a joint leaves its limits, or when a joint moves more than `max_joint_step` between neighbouring
waypoints (a jump through a singularity). The caller then checks the path for collisions and the
envelope and, when every profile is blocked, falls back to the corridor planner.
Frames: `world`; units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError
from rapid.kinematics import GantryIK, URAnalyticIK, fk_tcp

__all__ = ["StraightLine", "LinePath", "family_of"]

_TAU = 2.0 * math.pi


@dataclass(frozen=True)
class LinePath:
    """One tracked line: `path` (N, 7), the gantry `profile` name and the IK `family`."""

    path: np.ndarray
    profile: str
    family: int


def _line(T_a: np.ndarray, T_b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses at fractions `s` from `T_a` to `T_b`: position lerp, orientation slerp."""
    T = np.tile(np.eye(4), (len(s), 1, 1))
    R_rel = Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).as_rotvec()
    T[:, :3, :3] = T_a[:3, :3] @ Rotation.from_rotvec(s[:, None] * R_rel).as_matrix()
    T[:, :3, 3] = T_a[:3, 3] + s[:, None] * (T_b[:3, 3] - T_a[:3, 3])
    return T


def _soft_clip(g: np.ndarray, lo: float, hi: float, window: int = 9) -> np.ndarray:
    """Gantry profile(s) `(..., N)` clipped to the travel with the corners rounded (a moving
    average of the clipped profile, mirrored about its ends so the end values stay): a hard
    clip is a kink that a spline overshoots and TOPP-RA must crawl through. Stays in [lo, hi]."""
    c = np.clip(g, lo, hi)
    if c.shape[-1] < 3 or np.array_equal(c, g):
        return c
    h = window // 2
    first, last = c[..., :1], c[..., -1:]
    padded = np.concatenate(
        [2 * first - c[..., h:0:-1], c, 2 * last - c[..., -2 : -h - 2 : -1]], axis=-1
    )
    kernel = np.ones(window) / window
    sm = np.apply_along_axis(lambda x: np.convolve(x, kernel, mode="valid"), -1, padded)
    return np.clip(sm, lo, hi)


def family_of(core: URAnalyticIK, T_base_tool0: np.ndarray, q_arm: np.ndarray) -> int | None:
    """The closed-form family whose solution equals `q_arm` (6,) modulo 2 pi, or None."""
    best, best_err = None, 1e-5
    for k, sol in core.solve_list(np.asarray(T_base_tool0, dtype=float)):
        err = float(np.max(np.abs((np.asarray(sol) - q_arm + math.pi) % _TAU - math.pi)))
        if err < best_err:
            best, best_err = k, err
    return best


class StraightLine:
    """Cartesian straight-line tracking for one cell (see the module docstring).

    Args:
        spec: the cell.
        ik: the 7-DoF IK used for the `ik` gantry profile (default: `GantryIK(spec)`).
        step_m, step_rad: largest waypoint spacing in position [m] and orientation [rad].
        max_joint_step: largest joint change between neighbouring waypoints [rad, m].
    """

    def __init__(
        self,
        spec: CellSpec,
        ik: GantryIK | None = None,
        *,
        step_m: float = 0.02,
        step_rad: float = math.radians(4.0),
        max_joint_step: float = 0.15,
    ) -> None:
        self.spec = spec
        self.ik = ik or GantryIK(spec)
        self.core = URAnalyticIK(spec.arm)
        self.step_m, self.step_rad, self.max_joint_step = step_m, step_rad, max_joint_step
        T_wb0 = spec.T_world_gantry(0.0) @ spec.T_gantry_urbase()
        self._R_bw = T_wb0[:3, :3].T
        self._p_wb0 = T_wb0[:3, 3]
        self._axis_world = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
        self._T_tcp_tool0 = np.linalg.inv(spec.T_tool0_tcp())
        self.lower, self.upper = spec.q_lower, spec.q_upper

    def waypoints(self, T_start: np.ndarray, T_goal: np.ndarray) -> np.ndarray:
        """TCP poses `(N, 4, 4)` along the line, N >= 2."""
        p0, p1 = T_start[:3, 3], T_goal[:3, 3]
        R_rel = T_start[:3, :3].T @ T_goal[:3, :3]
        angle = math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(R_rel)) - 1.0))))
        n = max(
            1, math.ceil(np.linalg.norm(p1 - p0) / self.step_m), math.ceil(angle / self.step_rad)
        )
        return _line(T_start, T_goal, np.linspace(0.0, 1.0, n + 1))

    def _base_tool0(self, T_world_tcp: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flange rotation and position in the UR base frame for gantry positions `q0` (N,)."""
        T_w_tool0 = T_world_tcp @ self._T_tcp_tool0
        R = self._R_bw @ T_w_tool0[:, :3, :3]
        p_world_base = self._p_wb0 + q0[:, None] * self._axis_world
        p = (T_w_tool0[:, :3, 3] - p_world_base) @ self._R_bw.T
        return R, p

    def _track(
        self, T: np.ndarray, q0: np.ndarray, family: int, q_start: np.ndarray
    ) -> np.ndarray | str:
        """Arm joints along the line for gantry profile `q0`, or the reason it fails."""
        R, p = self._base_tool0(T, q0)
        q_all, valid = self.core.solve_components(R, p)
        if not np.all(valid[:, family]):
            i = int(np.argmin(valid[:, family]))
            return f"waypoint {i}/{len(T) - 1} has no solution in family {family} (reach or singularity)"
        q_arm = q_all[:, family, :]
        # 2 pi representatives: continuous from the start configuration.
        diffs = (np.diff(q_arm, axis=0) + math.pi) % _TAU - math.pi
        q_arm = q_start[1:] + np.concatenate([np.zeros((1, 6)), np.cumsum(diffs, axis=0)])
        q_arm[0] = q_start[1:]
        path = np.column_stack([q0, q_arm])
        steps = np.max(np.abs(np.diff(path, axis=0)), axis=1)
        big = np.flatnonzero(steps > self.max_joint_step)
        if len(big):
            # Fast but continuous (near a singularity) or a jump (through one)? Subdivide: a
            # continuous motion spreads over the sub-steps, a jump stays in one of them.
            inserts = {}
            for i in big:
                sub = self._refine(T[i], T[i + 1], q0[i], q0[i + 1], path[i], family)
                if isinstance(sub, str):
                    return sub
                inserts[int(i)] = sub
            rows = []
            for i in range(len(path)):
                rows.append(path[i : i + 1])
                if i in inserts:
                    rows.append(inserts[i])
            path = np.vstack(rows)
        bad = (path < self.lower) | (path > self.upper)
        if np.any(bad):
            i, j = (int(v) for v in np.argwhere(bad)[0])
            return f"joint {j} leaves its limits at waypoint {i}"
        return path

    def _refine(self, T_a, T_b, g_a, g_b, q_a, family, n: int = 8) -> np.ndarray | str:
        """The `n - 1` interior configurations between two waypoints, or why it is a jump."""
        s = np.linspace(0.0, 1.0, n + 1)[1:]
        T = _line(T_a, T_b, s)
        g = g_a + s * (g_b - g_a)
        R, p = self._base_tool0(T, g)
        q_all, valid = self.core.solve_components(R, p)
        if not np.all(valid[:, family]):
            return f"no solution in family {family} between waypoints (singularity)"
        q_arm = np.vstack([q_a[1:], q_all[:, family, :]])
        diffs = (np.diff(q_arm, axis=0) + math.pi) % _TAU - math.pi
        total = np.abs(diffs.sum(axis=0))
        worst = np.abs(diffs).max(axis=0)
        j = int(np.argmax(worst - 0.5 * total))
        if worst[j] > max(0.5 * total[j], self.max_joint_step):
            return f"joint {j + 1} jumps {worst[j]:.3f} between waypoints (singularity)"
        q_arm = q_a[1:] + np.cumsum(diffs, axis=0)
        return np.column_stack([g, q_arm])[:-1]

    def _screened(self, T, s, follow, family, q_start, keep: int = 8):
        """Gantry profiles ranked by their smallest singularity margin along the line.

        Candidates: linear from the start to each of `n` end positions over the travel, and the
        `follow` profile plus a linear ramp to each of `n` offsets. The margin of a waypoint is
        `min(|sin t5|, |sin t3|)` of the family's solution (0 where it has none); it is screened on
        every 4th waypoint and the best `keep` profiles are yielded (the caller tracks them in
        full).
        """
        lo, hi = self.lower[0], self.upper[0]
        q0s = q_start[0]
        ends = np.linspace(lo, hi, 15)
        offsets = np.linspace(-0.7, 0.7, 15)
        cands = np.vstack(
            [
                q0s + s[None, :] * (ends[:, None] - q0s),
                _soft_clip(follow[None, :] + s[None, :] * offsets[:, None], lo, hi),
            ]
        )
        idx = np.unique(np.concatenate([np.arange(0, len(s), 4), [len(s) - 1]]))
        sub = cands[:, idx]  # (C, M)
        C, M = sub.shape
        R, p = self._base_tool0(
            np.repeat(T[idx][None], C, axis=0).reshape(-1, 4, 4), sub.reshape(-1)
        )
        q_all, valid = self.core.solve_components(R, p)
        q = q_all[:, family, :].reshape(C, M, 6)
        ok = valid[:, family].reshape(C, M)
        margin = np.minimum(np.abs(np.sin(q[..., 4])), np.abs(np.sin(q[..., 2])))
        margin = np.where(ok, margin, 0.0).min(axis=1)
        travel = np.abs(np.diff(cands, axis=1)).sum(axis=1)
        order = np.lexsort((travel, -np.round(margin, 2)))
        for c in order[:keep]:
            if margin[c] <= 0.0:
                break
            yield ("screened", cands[c])

    def candidates(self, q_start: np.ndarray, T_goal: np.ndarray, q_goal: np.ndarray | None = None):
        """Yield `LinePath`s (or failure strings) for each gantry profile, in order."""
        q_start = np.asarray(q_start, dtype=float)
        T_start = fk_tcp(self.spec, q_start)
        T = self.waypoints(T_start, T_goal)
        R0, p0 = self._base_tool0(T_start[None], q_start[:1])
        T_b = np.eye(4)
        T_b[:3, :3], T_b[:3, 3] = R0[0], p0[0]
        family = family_of(self.core, T_b, q_start[1:])
        if family is None:
            raise PlanningError("start configuration is singular: no closed-form family matches it")
        s = np.linspace(0.0, 1.0, len(T))
        lo, hi = self.lower[0], self.upper[0]

        def profiles():
            if q_goal is not None:
                yield "joint_goal", q_start[0] + s * (q_goal[0] - q_start[0])
                return
            dx = (T[:, :3, 3] - T[0, :3, 3]) @ self._axis_world
            follow = _soft_clip(q_start[0] + dx, lo, hi)
            yield "follow", follow
            # Blocked: screen a family of smooth profiles for the singularity margin.
            yield from self._screened(T, s, follow, family, q_start)

        for name, q0 in profiles():
            q0 = q0.copy()
            q0[0] = q_start[0]
            out = self._track(T, q0, family, q_start)
            if isinstance(out, str):
                yield f"{name}: {out}"
                continue
            if q_goal is not None:
                err = float(np.max(np.abs(out[-1] - q_goal)))
                if err > 1e-6:
                    yield f"{name}: the line ends {err:.3g} from the joint goal (another branch)"
                    continue
                out[-1] = q_goal
            yield LinePath(out, name, family)
