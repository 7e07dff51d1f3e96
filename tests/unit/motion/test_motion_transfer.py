"""`CellMotion`: the cell's checks, choices and transfers. A transfer that moves the gantry and the
arm is executed in gantry-only and arm-only phases (what the real UR driver accepts), every phase
checked in the collision model and within the joint limits; a folded configuration and a blocked
straight move are refused or routed around; the socket resting on a head is accepted."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.mjcf import CoverShape
from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError
from rapid.kinematics.fk import fk_tcp
from rapid.motion.audit import audit_trajectories
from rapid.motion.collision import CollisionModel
from rapid.motion.timing import limit_ratios
from rapid.motion.transfer import CellMotion, move_duration_s

# the 6 in extension's axis through the forearm (docs/motion.md, the worst demo configuration)
Q_FOLDED = np.array([0.5731, 2.9747, -1.9605, -1.3758, 3.3363, -4.1134, 1.7802])


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


@pytest.fixture(scope="module")
def cover(spec) -> CoverShape:
    H = spec.battery.size_m[2]
    return CoverShape(top_z=H, flange_z=H - 0.005, flange_width_m=0.15, lip_m=0.02)


@pytest.fixture(scope="module")
def motion(spec, cover) -> CellMotion:
    return CellMotion(spec, CollisionModel(spec, cover=cover, parts_collide=False))


def _hover_configs(spec, motion, p_world):
    """A free hover configuration 5 cm over a head at `p_world` and its contact pose."""
    from rapid.skills.removal import task_pose

    T = task_pose(spec, p_world, spec.q_home())
    T_hover = T.copy()
    T_hover[:3, 3] -= 0.05 * T[:3, 2]
    from rapid.kinematics.gantry import GantryIK

    sol = GantryIK(spec).solve(T_hover, spec.q_home())
    for i in motion.order(sol, spec.q_home()):
        if motion.config_ok(sol.q[i]) and motion.task_ok(sol.q[i], T):
            return sol.q[i], T
    raise AssertionError("no free hover configuration")


def test_move_duration_matches_the_time_optimal_trapezoid(spec):
    from rapid.motion.timing import time_parameterize

    for dq in (np.array([0.3, 0, 0, 0, 0, 0, 0]), np.array([0, 1.0, -0.5, 0.2, 0, 0, 2.0])):
        traj = time_parameterize(spec, np.stack([np.zeros(7), dq]), method="trapezoid")
        assert float(move_duration_s(spec, dq)) == pytest.approx(traj.duration_s, abs=0.011)


def test_a_gantry_and_arm_transfer_is_split_into_pure_phases_all_checked(spec, motion, cover):
    centre = spec.T_world_battery()[:3, 3]
    H = spec.battery.size_m[2]
    q_a, _ = _hover_configs(spec, motion, centre + [-0.6, -0.55, H])
    q_b, _ = _hover_configs(spec, motion, centre + [0.2, -0.55, H])
    assert abs(q_b[0] - q_a[0]) > 0.05 and np.any(np.abs(q_b[1:] - q_a[1:]) > 1e-3)
    plan = motion.plan(q_a, q_b)
    kinds = [p.kind for p in plan.phases]
    assert "gantry" in kinds and "arm" in kinds and "joint" not in kinds
    samples = []
    for phase in plan.phases:
        dq = np.abs(np.diff(phase.trajectory.q, axis=0))
        moves_gantry = dq[:, 0] > 1e-9
        moves_arm = np.any(dq[:, 1:] > 1e-9, axis=1)
        assert not np.any(moves_gantry & moves_arm)  # what the UR driver accepts
        r = limit_ratios(spec, phase.trajectory)
        assert max(r.values()) <= 1.0 + 1e-6
        samples.append(phase.trajectory.q)
    path = np.concatenate(samples)
    np.testing.assert_allclose(path[0], q_a)
    np.testing.assert_allclose(path[-1], q_b)
    assert plan.duration_s >= plan.coordinated_s - 1e-9  # the split never beats coordinated
    report = audit_trajectories(spec, [path], margin_m=0.005, cover=cover)
    assert report.collisions == 0


def test_coordinated_when_the_split_is_off(spec, cover):
    m = CellMotion(spec, CollisionModel(spec, cover=cover, parts_collide=False), split=False)
    q0 = spec.q_home()
    q1 = q0.copy()
    q1[0] += 0.3
    q1[1] += 0.2
    plan = m.plan(q0, q1)
    assert [p.kind for p in plan.phases] == ["joint"]
    assert plan.duration_s == pytest.approx(plan.coordinated_s, abs=0.011)


def test_a_folded_configuration_is_refused_and_no_transfer_goes_there(spec, motion):
    assert not motion.config_ok(Q_FOLDED)
    with pytest.raises(PlanningError):
        motion.plan(spec.q_home(), Q_FOLDED)


def test_the_socket_resting_on_a_head_is_accepted_but_not_inside_the_cover(spec, motion, cover):
    """A contact pose may rest on a head (the socket near the sheet); free motion may not come
    down into the layer the heads stand in."""
    centre = spec.T_world_battery()[:3, 3]
    H = spec.battery.size_m[2]
    p_head = centre + [-0.6, -0.55, H]  # on the flange band
    q_hover, T = _hover_configs(spec, motion, p_head)
    flange_world = spec.T_world_battery()[2, 3] + cover.flange_z
    for depth_above_sheet, ok in ((0.004, True), (-0.002, False)):
        T_c = T.copy()
        T_c[2, 3] = flange_world + depth_above_sheet
        path = motion.line_path(q_hover, T_c)
        assert path is not None
        assert motion.config_ok(path[-1], resting=True) is ok
        assert not motion.config_ok(path[-1])  # free motion keeps out of the heads' zone
        assert fk_tcp(spec, path[-1])[2, 3] == pytest.approx(T_c[2, 3], abs=1e-6)


def test_rest_to_rest_is_the_verified_trapezoid_without_the_verification(spec):
    from rapid.motion.timing import rest_to_rest, time_parameterize

    rng = np.random.default_rng(3)
    for _ in range(5):
        q0 = spec.q_home()
        path = np.stack([q0, q0 + rng.uniform(-0.5, 0.5, 7) * [0.5, 1, 1, 1, 1, 1, 1]])
        path = np.clip(path, spec.q_lower, spec.q_upper)
        fast = rest_to_rest(spec, path)
        checked = time_parameterize(spec, path, method="trapezoid")
        assert fast.duration_s == pytest.approx(checked.duration_s, rel=1e-9)
        np.testing.assert_allclose(fast.q, checked.q, atol=1e-12)
        assert max(limit_ratios(spec, fast).values()) <= 1.0


def test_direct_route_ok_tells_a_candidate_reached_straight_from_one_needing_a_search(spec, motion):
    # two scan views of the demo: the quickest free configuration of the second is reached only
    # by a search (the forearm passes the 6 in extension inside the margin on every detour)
    q_from = np.array([0.55, 3.03, -2.08, -1.19, 3.27, -4.82, 1.78])
    q_quick = np.array([0.55, 2.56, -1.55, -1.89, 3.44, -2.15, 1.78])
    assert motion.config_ok(q_from) and motion.config_ok(q_quick)
    assert not motion.direct_route_ok(q_from, q_quick)
    assert "rrt" in motion.plan(q_from, q_quick).route

    from rapid.kinematics.gantry import GantryIK

    res = GantryIK(spec).solve(fk_tcp(spec, q_quick), q_from)
    direct = [
        res.q[i]
        for i in motion.order(res, q_from)
        if motion.config_ok(res.q[i]) and motion.direct_route_ok(q_from, res.q[i])
    ]
    assert direct, "no candidate of the same pose is reached by straight segments"
    plan = motion.plan(q_from, direct[0])
    assert plan.route == "direct" and len(plan.phases) == 1
    assert np.allclose(fk_tcp(spec, direct[0]), fk_tcp(spec, q_quick), atol=1e-6)
    assert motion.path_ok(plan.phases[0].path)
