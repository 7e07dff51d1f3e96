"""Joint-space RRT-Connect through OMPL 2's Python bindings, with path simplification.

State validity and motion validity are `rapid.motion.validity.StateValidity`: OMPL's own discrete
motion check (a fraction of the space's extent, coarse by default) is replaced by a motion validator
that samples every segment so that no robot point moves more than a stated distance between
samples (see `rapid.motion.collision`). The tree is grown and the path simplified at
`explore_factor` x the collision model's resolution; the simplified path is then checked at the
model's own resolution, and when that fails the search is repeated at full resolution. The straight
segment start -> goal is tried first (at full resolution).

OMPL's random generator is process-wide: `seed_ompl(seed)` before the first plan makes a run
reproducible (a benchmark does this once).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rapid.errors import PlanningError
from rapid.motion.validity import StateValidity

__all__ = ["rrt_connect", "seed_ompl", "DEFAULT_RANGE"]

DEFAULT_RANGE = 1.0
"""RRT-Connect's extension length in the joint space's Euclidean metric [rad, m]."""

_SEEDED: list[int] = []


def _ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # pragma: no cover - a default dependency
        raise PlanningError(
            "the rrt and corridor planners need OMPL (a default dependency): "
            "pip install -c constraints.txt ompl"
        ) from exc
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    return ob, og, ou


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's process-wide generator. Effective only before OMPL first samples; returns
    whether this call took effect."""
    _, _, ou = _ompl()
    if _SEEDED:
        return _SEEDED[0] == seed
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    _SEEDED.append(seed)
    return True


def rrt_connect(
    validity: StateValidity,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    timeout_s: float = 5.0,
    simplify_s: float = 0.5,
    range_: float = DEFAULT_RANGE,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    explore_factor: float = 4.0,
    direct: bool = True,
) -> np.ndarray:
    """A valid joint-space path `(N, 7)` from `q_start` to `q_goal` (both must be valid states).

    Args:
        validity: the state / motion validity (collision model, envelope, optional corridor).
        timeout_s: planning budget [s] (simplification has its own, `simplify_s`).
        range_: RRT-Connect's extension length.
        lower, upper: optional tighter sampling bounds (default: the joint limits).
        explore_factor: exploration resolution relative to the collision model's.
        direct: try the straight segment first.

    Raises:
        PlanningError: no path within the budget.
    """
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    t0 = time.perf_counter()
    if direct and validity.segment_ok(q_start, q_goal):
        return np.stack([q_start, q_goal])
    factors = (explore_factor, 1.0) if explore_factor > 1.0 else (1.0,)
    last = None
    for factor in factors:
        left = timeout_s - (time.perf_counter() - t0)
        if left <= 0:
            break
        explore = validity.coarse(factor) if factor != 1.0 else validity
        try:
            path = _solve(explore, q_start, q_goal, left, simplify_s, range_, lower, upper)
        except PlanningError as exc:
            last = exc
            continue
        if factor == 1.0 or validity.path_ok(path):
            return path
        last = PlanningError("the coarse path failed the check at full resolution")
    raise last or PlanningError(f"RRT-Connect: budget of {timeout_s:.2f} s spent")


def _solve(validity, q_start, q_goal, timeout_s, simplify_s, range_, lower, upper) -> np.ndarray:
    ob, og, _ = _ompl()
    spec = validity.spec
    lo = spec.q_lower if lower is None else np.maximum(lower, spec.q_lower)
    hi = spec.q_upper if upper is None else np.minimum(upper, spec.q_upper)
    lo = np.minimum(lo, np.minimum(q_start, q_goal))
    hi = np.maximum(hi, np.maximum(q_start, q_goal))
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()

    def as_q(state) -> np.ndarray:
        return np.array([state[i] for i in range(7)])

    def state_valid(state) -> bool:
        q = as_q(state)
        # The query's own endpoints were checked by the caller without the inset.
        if np.array_equal(q, q_start) or np.array_equal(q, q_goal):
            return True
        return validity.state_ok(q, inset=True)

    ss.setStateValidityChecker(state_valid)

    class _Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
            return validity.segment_ok(as_q(s1), as_q(s2))

    motion = _Motion(si)
    si.setMotionValidator(motion)
    start, goal = space.allocState(), space.allocState()
    for i in range(7):
        start[i] = float(q_start[i])
        goal[i] = float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setRange(float(range_))
    ss.setPlanner(planner)
    ss.setup()
    t0 = time.perf_counter()
    status = ss.solve(float(timeout_s))
    if not (status and ss.haveExactSolutionPath()):
        raise PlanningError(
            f"RRT-Connect found no path in {time.perf_counter() - t0:.2f} s "
            f"(budget {timeout_s:.2f} s, {validity.checks} state checks)"
        )
    if simplify_s > 0:
        ss.simplifySolution(float(simplify_s))
    states = ss.getSolutionPath().getStates()
    path = np.array([as_q(s) for s in states])
    path[0], path[-1] = q_start, q_goal
    # Drop repeated vertices; re-check the whole path once (the simplifier used the same checks).
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)
    path = path[keep]
    if len(path) == 1:
        path = np.vstack([path, path])
    del ss, si, motion, planner
    if not math.isfinite(float(np.sum(path))):  # pragma: no cover
        raise PlanningError("non-finite path")
    return path
