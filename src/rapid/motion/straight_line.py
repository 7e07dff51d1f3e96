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
from scipy.spatial.transform import Rotation, Slerp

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


def family_of(core: URAnalyticIK, T_base_tool0: np.ndarray, q_arm: np.ndarray) -> int | None:
    """The closed-form family whose solution equals `q_arm` (6,) modulo 2 pi, or None."""
    q, valid = core.solve_batch(np.asarray(T_base_tool0, dtype=float)[None])
    err = np.max(np.abs((q[0] - q_arm + math.pi) % _TAU - math.pi), axis=1)
    err = np.where(valid[0], err, np.inf)
    k = int(np.argmin(err))
    return k if err[k] < 1e-5 else None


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
        step_m: float = 0.01,
        step_rad: float = math.radians(2.0),
        max_joint_step: float = 0.2,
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
        rots = Rotation.from_matrix(np.stack([T_start[:3, :3], T_goal[:3, :3]]))
        angle = float((rots[0].inv() * rots[1]).magnitude())
        n = max(
            1, math.ceil(np.linalg.norm(p1 - p0) / self.step_m), math.ceil(angle / self.step_rad)
        )
        s = np.linspace(0.0, 1.0, n + 1)
        T = np.tile(np.eye(4), (n + 1, 1, 1))
        T[:, :3, :3] = Slerp([0.0, 1.0], rots)(s).as_matrix()
        T[:, :3, 3] = p0 + s[:, None] * (p1 - p0)
        return T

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
        step = np.max(np.abs(np.diff(path, axis=0)), axis=0)
        if np.any(step > self.max_joint_step):
            j = int(np.argmax(step))
            return f"joint {j} jumps {step[j]:.3f} between waypoints (singularity)"
        bad = (path < self.lower) | (path > self.upper)
        if np.any(bad):
            i, j = (int(v) for v in np.argwhere(bad)[0])
            return f"joint {j} leaves its limits at waypoint {i}"
        return path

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
            yield "follow", np.clip(q_start[0] + dx, lo, hi)
            sol = self.ik.solve(T_goal, q_start)  # only when following is blocked
            seen: list[float] = []
            for q, fam in zip(sol.q, sol.family, strict=True):
                if int(fam) == family and all(abs(q[0] - g) > 1e-6 for g in seen):
                    seen.append(float(q[0]))
                    yield "ik", q_start[0] + s * (q[0] - q_start[0])
                if len(seen) == 2:
                    break
            yield "fixed", np.full(len(T), q_start[0])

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
