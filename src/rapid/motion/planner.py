"""Motion planning for the cell: `MotionPlanner.plan(q_start, goal, planner=...) -> MotionPlan`.

Planners (all return a joint-space path `q = [gantry_m, j1..j6]` that is collision-free, inside
the joint limits and with the TCP inside `spec.workspace` at the collision model's resolution, see
`rapid.motion.collision`, plus a timed trajectory within the speed / acceleration limits):

- `rrt`: joint-space RRT-Connect (OMPL) with path simplification;
- `corridor`: the same with the paper's corridor (`rapid.motion.corridor`) on the TCP position
  as part of state validity; the direct joint-space segment is tried first, then RRT-Connect
  sampling near start and goal, then over the whole joint space;
- `straight_line`: the TCP on a Cartesian straight line (`rapid.motion.straight_line`); when
  every gantry profile is blocked it falls back to `corridor` (`MotionPlan.planner` says which
  planner produced the path, `fallback` why).

A goal is a TCP pose `T_world_tcp` (4x4, `world`) or a configuration (7,). Before planning, the
start and the goal are checked against the joint limits and the workspace envelope
(`WorkspaceViolation`, nothing planned); a colliding start or goal, or no path within the budget,
raises `PlanningError`. For a pose goal, `rrt` and `corridor` plan to the best collision-free
solution of `GantryIK` (ranked by its cost, from `q_start`).

Timing: `rrt` and `corridor` paths (a few vertices) are timed rest-to-rest along each segment
(exact: the trajectory's samples lie on the validated path); `straight_line` paths (dense, smooth)
with TOPP-RA, and the executed polyline (the trajectory's samples) is checked again at the same
resolution, since the spline through the waypoints is not the polyline itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rapid.cell.mjcf import PartGeom
from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError, WorkspaceViolation
from rapid.kinematics import GantryIK, fk_tcp
from rapid.motion.collision import DEFAULT_MARGIN_M, CollisionModel
from rapid.motion.corridor import PAPER_HALF_WIDTH_M, PAPER_PADDING_M, Corridor
from rapid.motion.rrt import rrt_connect
from rapid.motion.straight_line import LinePath, StraightLine
from rapid.motion.timing import Trajectory, time_parameterize
from rapid.motion.validity import StateValidity

__all__ = ["MotionPlan", "MotionPlanner", "plan_motion", "PLANNERS", "PlannerName"]

PlannerName = Literal["rrt", "corridor", "straight_line"]
PLANNERS: tuple[str, ...] = ("rrt", "corridor", "straight_line")


@dataclass(frozen=True)
class MotionPlan:
    """A planned, timed motion.

    Attributes:
        requested: the planner asked for.
        planner: the planner that produced the path (`corridor` after a straight-line fallback).
        path: `(N, 7)` joint-space waypoints, valid along every segment [m, rad].
        trajectory: the timed samples the arm executes (`Trajectory`, `.joint_trajectory()`).
        q_goal: the final configuration `(7,)`.
        plan_time_s: wall time of planning, timing and the final check [s].
        tcp_path_m: length of the TCP's path along the trajectory [m].
        fallback: why `straight_line` fell back (None when it did not).
        corridor: the corridor used (None for `rrt` / `straight_line`).
    """

    requested: str
    planner: str
    path: np.ndarray
    trajectory: Trajectory
    q_goal: np.ndarray
    plan_time_s: float
    tcp_path_m: float
    fallback: str | None = None
    corridor: Corridor | None = field(default=None, repr=False)

    @property
    def duration_s(self) -> float:
        """Duration of the timed trajectory [s]."""
        return self.trajectory.duration_s


class MotionPlanner:
    """Plans motions in one cell state (parts present, cover on or off).

    Args:
        spec: the cell.
        parts: plan parts as collision primitives (`rapid.cell.mjcf.PartGeom`).
        cover: whether the pack's top cover is in place.
        margin_m: collision margin (and resolution) [m].
        ik: the 7-DoF IK (default `GantryIK(spec)`).
        corridor_padding_m, corridor_half_width_m: the corridor's shape (the paper's by default).
        parts_collide: whether the part primitives are obstacles.

    Every configuration of a plan keeps `margin_m` from every obstacle, parts included: plan to an
    approach pose at least that far above a fastener; the final approach onto it is a
    force-controlled move, not a planned one. Build one planner per cell state (a removed cover
    or part changes the model) and reuse it: construction compiles the MuJoCo model (~10 ms).
    """

    def __init__(
        self,
        spec: CellSpec,
        parts: Iterable[PartGeom] | None = None,
        *,
        cover: bool = True,
        margin_m: float = DEFAULT_MARGIN_M,
        ik: GantryIK | None = None,
        corridor_padding_m: float = PAPER_PADDING_M,
        corridor_half_width_m: float = PAPER_HALF_WIDTH_M,
        parts_collide: bool = True,
    ) -> None:
        self.spec = spec
        self.collision = CollisionModel(
            spec, parts, cover=cover, margin_m=margin_m, parts_collide=parts_collide
        )
        self.validity = StateValidity(self.collision)
        self.ik = ik or GantryIK(spec)
        self.line = StraightLine(spec, self.ik)
        self.line_screen_stride = 2
        self.corridor_padding_m = corridor_padding_m
        self.corridor_half_width_m = corridor_half_width_m
        import toppra  # noqa: F401 - heavy import paid once here, not inside a timed plan

    # ---- inputs ----------------------------------------------------------------------------
    def _check_start(self, q_start: np.ndarray) -> np.ndarray:
        q = np.asarray(q_start, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise WorkspaceViolation(
                f"start: needs 7 finite values [gantry_m, j1..j6], got shape {q.shape}"
            )
        self.validity.require(q, "start")
        return q

    def _check_goal(self, goal: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(q_goal or None, T_goal) after the envelope / limit checks."""
        g = np.asarray(goal, dtype=float)
        if g.shape == (7,):
            if not np.all(np.isfinite(g)):
                raise WorkspaceViolation("goal: joint goal contains NaN or inf")
            self.validity.require(g, "goal")
            return g, fk_tcp(self.spec, g)
        if g.shape != (4, 4):
            raise WorkspaceViolation(
                f"goal: needs a 4x4 T_world_tcp or 7 joint values, got shape {g.shape}"
            )
        if not np.all(np.isfinite(g)):
            raise WorkspaceViolation("goal: T_world_tcp contains NaN or inf")
        R = g[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise WorkspaceViolation("goal: T_world_tcp's rotation is not orthonormal")
        msg = self.spec.workspace.violation(g[:3, 3])
        if msg:
            raise WorkspaceViolation(f"goal: TCP {msg}")
        return None, g

    def goal_configurations(
        self, q_start: np.ndarray, T_goal: np.ndarray, validity: StateValidity | None = None
    ) -> np.ndarray:
        """Valid IK solutions `(n, 7)` for `T_goal`, best `GantryIK` cost first."""
        v = validity or self.validity
        sol = self.ik.solve(T_goal, q_start)
        return np.array([q for q in sol.q if v.state_ok(q)]).reshape(-1, 7)

    # ---- planning --------------------------------------------------------------------------
    def plan(
        self,
        q_start: np.ndarray,
        goal: np.ndarray,
        planner: PlannerName = "straight_line",
        *,
        timeout_s: float = 5.0,
    ) -> MotionPlan:
        """Plan from `q_start` (7,) to `goal` (4x4 `T_world_tcp` or 7 joints) with `planner`."""
        if planner not in PLANNERS:
            raise PlanningError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise PlanningError(f"timeout_s must be > 0, got {timeout_s}")
        t0 = time.perf_counter()
        q_start = self._check_start(q_start)
        q_goal, T_goal = self._check_goal(goal)
        fallback = None
        if planner == "straight_line":
            result = self._straight_line(q_start, T_goal, q_goal)
            if isinstance(result, tuple):
                path, traj = result
                return self._finish("straight_line", "straight_line", path, traj, t0)
            fallback = result
            planner_used = "corridor"
        else:
            planner_used = planner
        remaining = timeout_s - (time.perf_counter() - t0)
        if remaining <= 0:
            raise PlanningError(f"{planner}: budget of {timeout_s:.2f} s spent ({fallback})")
        if planner_used == "rrt":
            path, traj, corridor = *self._rrt(q_start, T_goal, q_goal, remaining), None
        else:
            path, traj, corridor = self._corridor(q_start, T_goal, q_goal, remaining)
        return self._finish(planner, planner_used, path, traj, t0, fallback, corridor)

    def _finish(self, requested, used, path, traj, t0, fallback=None, corridor=None) -> MotionPlan:
        p = fk_tcp(self.spec, traj.q)[:, :3, 3]
        tcp_len = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        return MotionPlan(
            requested=requested,
            planner=used,
            path=path,
            trajectory=traj,
            q_goal=path[-1].copy(),
            plan_time_s=time.perf_counter() - t0,
            tcp_path_m=tcp_len,
            fallback=fallback,
            corridor=corridor,
        )

    def _timed(self, path: np.ndarray, validity: StateValidity) -> Trajectory:
        """Rest-to-rest along a valid polyline: its samples lie on the validated path."""
        return time_parameterize(self.spec, path, method="trapezoid")

    def _straight_line(self, q_start, T_goal, q_goal) -> tuple[np.ndarray, Trajectory] | str:
        reasons = []
        try:
            for cand in self.line.candidates(q_start, T_goal, q_goal):
                if not isinstance(cand, LinePath):
                    reasons.append(cand)
                    continue
                # Cheap first: the waypoints themselves (no interior samples, no timing).
                if not all(
                    self.validity.state_ok(q) for q in cand.path[:: self.line_screen_stride]
                ):
                    reasons.append(f"{cand.profile}: blocked at a waypoint")
                    continue
                traj = time_parameterize(self.spec, cand.path, method="toppra")
                if self.validity.path_ok(traj.q):
                    return cand.path, traj
                reasons.append(f"{cand.profile}: blocked (collision or envelope)")
        except PlanningError as exc:
            reasons.append(str(exc))
        return "straight line: " + "; ".join(reasons)

    def _goals(self, q_start, T_goal, q_goal, validity) -> np.ndarray:
        if q_goal is not None:
            if not validity.state_ok(q_goal):
                validity.require(q_goal, "goal")
                raise PlanningError(f"goal: {validity.why_invalid(q_goal) or 'invalid'}")
            return q_goal[None]
        goals = self.goal_configurations(q_start, T_goal, validity)
        if not len(goals):
            raise PlanningError(
                "goal: no collision-free IK solution (GantryIK found "
                f"{len(self.ik.solve(T_goal, q_start))} before the collision check)"
            )
        return goals

    def _rrt(self, q_start, T_goal, q_goal, budget_s: float):
        t0 = time.perf_counter()
        goals = self._goals(q_start, T_goal, q_goal, self.validity)
        last = None
        for qg in goals[:3]:
            left = budget_s - (time.perf_counter() - t0)
            if left <= 0:
                break
            try:
                path = rrt_connect(self.validity, q_start, qg, timeout_s=left, direct=True)
            except PlanningError as exc:
                last = exc
                continue
            return path, self._timed(path, self.validity)
        raise PlanningError(f"rrt: no path within {budget_s:.2f} s ({last})")

    def _corridor(self, q_start, T_goal, q_goal, budget_s: float):
        t0 = time.perf_counter()
        p_start = fk_tcp(self.spec, q_start)[:3, 3]
        corridor = Corridor.between(
            p_start,
            T_goal[:3, 3],
            padding_m=self.corridor_padding_m,
            half_width_m=self.corridor_half_width_m,
        )
        validity = StateValidity(self.collision, corridor)
        goals = self._goals(q_start, T_goal, q_goal, validity)
        # 1. the direct joint-space segment
        for qg in goals[:3]:
            if validity.segment_ok(q_start, qg):
                path = np.stack([q_start, qg])
                return path, self._timed(path, validity), corridor
        # 2. RRT-Connect near start and goal, then 3. over the whole joint space
        last = None
        for qg in goals[:2]:
            for local in (True, False):
                left = budget_s - (time.perf_counter() - t0)
                if left <= 0:
                    break
                lo = hi = None
                if local:
                    pad = np.array([0.5, 1.0, 1.0, 1.0, 1.5, 1.5, 1.5])
                    lo = np.minimum(q_start, qg) - pad
                    hi = np.maximum(q_start, qg) + pad
                try:
                    path = rrt_connect(
                        validity,
                        q_start,
                        qg,
                        timeout_s=min(left, 0.5 * budget_s) if local else left,
                        range_=0.5,
                        lower=lo,
                        upper=hi,
                        direct=False,
                    )
                except PlanningError as exc:
                    last = exc
                    continue
                return path, self._timed(path, validity), corridor
        raise PlanningError(f"corridor: no path within {budget_s:.2f} s ({last})")


_PLANNERS: dict[int, MotionPlanner] = {}


def plan_motion(
    spec: CellSpec,
    q_start: np.ndarray,
    goal: np.ndarray,
    planner: PlannerName = "straight_line",
    *,
    timeout_s: float = 5.0,
) -> MotionPlan:
    """Plan with a `MotionPlanner` for `spec` (cover on, no parts), cached per spec object."""
    mp = _PLANNERS.get(id(spec))
    if mp is None or mp.spec is not spec:
        mp = MotionPlanner(spec)
        _PLANNERS.clear()
        _PLANNERS[id(spec)] = mp
    return mp.plan(q_start, goal, planner, timeout_s=timeout_s)
