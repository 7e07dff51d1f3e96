"""Planners: every returned trajectory re-validated by an independent dense check.

The independent check shares nothing with the planners' checking code: a fresh MuJoCo model of the
cell with no margin, the executed polyline (the trajectory's samples) interpolated so that no joint
moves more than 2 mrad (0.5 mm for the gantry) between checks, MuJoCo's own contact test, and the
TCP from `rapid.kinematics.fk_tcp` for the envelope and the corridor.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rapid.cell.mjcf import PartGeom, build_cell_mjcf
from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError, WorkspaceViolation
from rapid.kinematics import fk_tcp
from rapid.motion import MotionPlanner, plan_motion
from rapid.motion.bench import sample_pairs
from rapid.motion.rrt import seed_ompl
from rapid.motion.timing import limit_ratios

SPEC = CellSpec.default()


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    seed_ompl(0)
    return MotionPlanner(SPEC)


@pytest.fixture(scope="module")
def pairs(planner: MotionPlanner) -> list[tuple[np.ndarray, np.ndarray]]:
    return sample_pairs(planner, 6, seed=4)


class DenseCheck:
    """Independent re-validation of an executed joint polyline (see the module docstring)."""

    def __init__(self, spec: CellSpec, parts=None) -> None:
        self.spec = spec
        self.m = mujoco.MjModel.from_xml_string(build_cell_mjcf(spec, parts))
        self.d = mujoco.MjData(self.m)

    def dense(self, q: np.ndarray) -> np.ndarray:
        out = [q[:1]]
        for a, b in zip(q[:-1], q[1:], strict=True):
            step = np.abs(b - a) / np.array([0.0005] + [0.002] * 6)
            n = max(1, math.ceil(float(step.max())))
            out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
        return np.vstack(out)

    def collisions(self, q: np.ndarray) -> list[tuple[str, str, float]]:
        bad = []
        for x in self.dense(q):
            self.d.qpos[:] = x
            mujoco.mj_forward(self.m, self.d)
            for c in self.d.contact[: self.d.ncon]:
                if c.dist < 0:
                    bad.append((self.m.geom(c.geom1).name, self.m.geom(c.geom2).name, c.dist))
        return bad

    def tcp(self, q: np.ndarray) -> np.ndarray:
        return fk_tcp(self.spec, self.dense(q))[:, :3, 3]


@pytest.fixture(scope="module")
def dense() -> DenseCheck:
    return DenseCheck(SPEC)


def _check_plan(spec: CellSpec, plan, dense: DenseCheck, q_start, T_goal) -> None:
    q = plan.trajectory.q
    assert dense.collisions(q) == []
    assert np.all(q >= spec.q_lower) and np.all(q <= spec.q_upper)
    assert np.all(spec.workspace.contains(dense.tcp(q)))
    assert max(limit_ratios(spec, plan.trajectory).values()) <= 1.0 + 1e-9
    np.testing.assert_allclose(q[0], q_start, atol=1e-12)
    T_end = fk_tcp(spec, q[-1])
    np.testing.assert_allclose(T_end[:3, 3], T_goal[:3, 3], atol=1e-6)
    np.testing.assert_allclose(T_end[:3, :3], T_goal[:3, :3], atol=1e-6)
    assert plan.duration_s > 0 and plan.plan_time_s > 0 and plan.tcp_path_m > 0


@pytest.mark.parametrize("name", ["rrt", "corridor", "straight_line"])
def test_every_plan_passes_the_independent_dense_check(
    planner: MotionPlanner, pairs, dense: DenseCheck, name: str
) -> None:
    for q_start, T_goal in pairs:
        plan = planner.plan(q_start, T_goal, name, timeout_s=10.0)
        assert plan.requested == name
        _check_plan(SPEC, plan, dense, q_start, T_goal)
        if plan.planner == "corridor":
            p = dense.tcp(plan.trajectory.q)
            assert plan.corridor is not None
            assert np.all(plan.corridor.contains(p)), float(plan.corridor.excursion_m(p).max())


def test_straight_lines_are_straight(planner: MotionPlanner, pairs, dense: DenseCheck) -> None:
    lines = 0
    for q_start, T_goal in pairs:
        plan = planner.plan(q_start, T_goal, "straight_line")
        if plan.planner != "straight_line":
            assert plan.fallback and plan.fallback.startswith("straight line")
            continue
        lines += 1
        assert plan.fallback is None
        a, b = fk_tcp(SPEC, q_start)[:3, 3], T_goal[:3, 3]
        p = dense.tcp(plan.trajectory.q)
        u = (b - a) / np.linalg.norm(b - a)
        off = (p - a) - np.outer((p - a) @ u, u)
        assert float(np.linalg.norm(off, axis=1).max()) < 0.002  # within 2 mm of the line
        along = (p - a) @ u
        assert along.min() > -0.002 and along.max() < np.linalg.norm(b - a) + 0.002
        assert plan.tcp_path_m == pytest.approx(np.linalg.norm(b - a), rel=0.02)
    assert lines >= len(pairs) // 2


def test_a_blocked_line_falls_back_to_the_corridor(planner: MotionPlanner) -> None:
    # A pillar on the pack halfway between two poses blocks the straight line.
    q_start, T_goal = None, None
    for q, T in sample_pairs(planner, 12, seed=9):
        a, b = fk_tcp(SPEC, q)[:3, 3], T[:3, 3]
        plan = planner.plan(q, T, "straight_line")
        if plan.planner == "straight_line" and np.linalg.norm(b[:2] - a[:2]) > 0.6:
            q_start, T_goal = q, T
            break
    assert q_start is not None
    mid = 0.5 * (fk_tcp(SPEC, q_start)[:3, 3] + T_goal[:3, 3])
    top = SPEC.battery.placement.position.z + SPEC.battery.size_m[2]
    pillar = PartGeom("pillar", (mid[0], mid[1], top), radius_m=0.04, height_m=mid[2] - top + 0.1)
    blocked = MotionPlanner(SPEC, [pillar])
    try:
        plan = blocked.plan(q_start, T_goal, "straight_line", timeout_s=10.0)
    except PlanningError:
        pytest.skip("the corridor cannot pass this pillar either")
    assert plan.requested == "straight_line" and plan.planner == "corridor"
    assert "blocked" in plan.fallback
    _check_plan(SPEC, plan, DenseCheck(SPEC, [pillar]), q_start, T_goal)


def test_joint_goals_are_reached_exactly(planner: MotionPlanner, pairs) -> None:
    q_start, T_goal = pairs[0]
    q_goal = planner.goal_configurations(q_start, T_goal)[0]
    for name in ("rrt", "corridor", "straight_line"):
        plan = planner.plan(q_start, q_goal, name)
        np.testing.assert_allclose(plan.trajectory.q[-1], q_goal, atol=1e-12)
        np.testing.assert_allclose(plan.q_goal, q_goal, atol=1e-12)


def test_plan_motion_function_and_zero_motion(pairs) -> None:
    q_start, T_goal = pairs[1]
    plan = plan_motion(SPEC, q_start, T_goal, "rrt")
    assert plan.planner == "rrt"
    still = plan_motion(SPEC, q_start, fk_tcp(SPEC, q_start), "straight_line")
    assert still.duration_s == pytest.approx(0.0, abs=1e-9)


def _pose(x: float, y: float, z: float) -> np.ndarray:
    T = fk_tcp(SPEC, SPEC.q_home()).copy()
    T[:3, 3] = (x, y, z)
    return T


@pytest.mark.parametrize(
    ("goal", "match"),
    [
        (_pose(1.0, 0.0, 0.5), "goal: TCP target z = 0.5000 m is outside the workspace envelope"),
        (_pose(1.0, 1.2, 1.0), "goal: TCP target y = 1.2000 m is outside"),
        (_pose(-0.5, 0.0, 1.0), "goal: TCP target x = -0.5000 m is outside"),
        (np.full((4, 4), np.nan), "goal: T_world_tcp contains NaN"),
        (np.eye(3), "goal: needs a 4x4 T_world_tcp or 7 joint values"),
        (np.diag([1.0, 1.0, -1.0, 1.0]) + np.array([[0, 0, 0, 1.0]] * 3 + [[0] * 4]), "rotation"),
        (np.r_[SPEC.q_home()[:6], 7.0], "goal: j6 = 7.0000 rad is outside the limits"),
        (np.r_[2.5, SPEC.q_home()[1:]], "goal: gantry = 2.5000 m is outside the limits"),
    ],
)
def test_targets_outside_the_envelope_or_limits_are_refused(
    planner: MotionPlanner, goal: np.ndarray, match: str
) -> None:
    with pytest.raises(WorkspaceViolation, match=match):
        planner.plan(SPEC.q_home(), goal, "straight_line")


def test_bad_starts_planners_and_colliding_goals(planner: MotionPlanner) -> None:
    T = fk_tcp(SPEC, SPEC.q_home())
    with pytest.raises(WorkspaceViolation, match="start: gantry = -0.1000 m"):
        planner.plan(np.r_[-0.1, SPEC.q_home()[1:]], T)
    with pytest.raises(WorkspaceViolation, match="start: needs 7 finite values"):
        planner.plan(np.zeros(3), T)
    with pytest.raises(PlanningError, match="unknown planner 'prm'"):
        planner.plan(SPEC.q_home(), T, "prm")  # type: ignore[arg-type]
    # a goal 3 mm above the cover: the socket is inside the collision margin
    top = SPEC.battery.placement.position.z + SPEC.battery.size_m[2]
    low = T.copy()
    low[2, 3] = max(top + 0.003, SPEC.workspace.min.z)
    with pytest.raises(PlanningError, match="goal"):
        planner.plan(SPEC.q_home(), low, "rrt")
