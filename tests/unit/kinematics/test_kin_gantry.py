"""GantryIK: exact solutions, filters checked independently, ranking, batch = single, bad input.

Every test runs with both backends (`compiled` where numba imports, and `numpy`)."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.geometry import rot_x, rot_z, translation
from rapid.kinematics import GantryIK, IKFilters, IKWeights, fk_tcp, ur_ik
from rapid.kinematics.bench import sample_goal_poses

SPEC = CellSpec.default()
HOME = SPEC.q_home()
GOALS = sample_goal_poses(SPEC, 300, np.random.default_rng(11))
COVER_TOP = SPEC.battery.placement.position.z + SPEC.battery.size_m[2]


BACKENDS = ["compiled", "numpy"] if importlib.util.find_spec("numba") else ["numpy"]


@pytest.fixture(scope="module", params=BACKENDS)
def ik(request) -> GantryIK:
    return GantryIK(SPEC, backend=request.param)


def socket_down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return translation(x, y, z) @ rot_z(yaw) @ rot_x(math.pi)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, len(GOALS.T_world_tcp) - 1), st.floats(0.0, 2.1))
def test_every_solution_reaches_the_goal_and_passes_the_filters(ik, i, q0):
    T = GOALS.T_world_tcp[i]
    q_cur = HOME.copy()
    q_cur[0] = q0
    r = ik.solve(T, q_cur)
    assert len(r) > 0 or abs(q0 - GOALS.q_source[i, 0]) > 0.9
    if not r:
        return
    err = np.abs(fk_tcp(SPEC, r.q) - T).max()
    assert err < 1e-9, err
    # the filters and cost, recomputed from the full FK in world (independent geometry)
    ev = ik.evaluate(r.q, q_cur)
    assert ev["valid"].all()
    np.testing.assert_allclose(ev["cost"], r.cost, rtol=1e-9)
    np.testing.assert_allclose(ev["clearance_m"], r.clearance_m, rtol=1e-12)
    np.testing.assert_allclose(ev["triangle_area_m2"], r.triangle_area_m2, rtol=1e-9)
    np.testing.assert_allclose(ev["manipulability"], r.manipulability, rtol=1e-9)
    assert np.all(np.diff(r.cost) >= 0)
    assert np.all(np.abs(r.q[:, 0] - q0) <= 1.0 + 1e-12)


def test_thousands_of_goal_poses_round_trip_to_1e9(ik):
    goals = sample_goal_poses(SPEC, 1000, np.random.default_rng(5), tilt_deg=30.0)
    res = ik.solve_batch(goals.T_world_tcp, HOME)
    assert res.found.mean() >= 0.999
    ok = np.isfinite(res.cost)
    T_rep = np.repeat(goals.T_world_tcp, res.n_valid, axis=0)
    assert ok.sum() == len(T_rep) > 10_000
    err = np.abs(fk_tcp(SPEC, res.q[ok]) - T_rep).max()
    assert err < 1e-9, err


def test_result_is_complete_against_the_scalar_solver(ik):
    """Union over the candidates of the scalar closed form, filtered by `evaluate`, is exactly the
    set of returned solutions."""
    T = GOALS.T_world_tcp[7]
    r = ik.solve(T, HOME)
    expected = []
    T_tool0 = T @ np.linalg.inv(SPEC.T_tool0_tcp())
    for q0 in ik.gantry_candidates(HOME[0]):
        T_wb = SPEC.T_world_gantry(q0) @ SPEC.T_gantry_urbase()
        for sol in ur_ik(np.linalg.inv(T_wb) @ T_tool0):
            # nearest representative within limits, as documented
            k = np.round((HOME[1:] - sol) / (2 * math.pi))
            rep = sol + 2 * math.pi * k
            rep = np.where(rep > SPEC.q_upper[1:], rep - 2 * math.pi, rep)
            rep = np.where(rep < SPEC.q_lower[1:], rep + 2 * math.pi, rep)
            q = np.array([q0, *rep])
            if ik.is_valid(q):
                expected.append(q)
    expected = np.array(expected)
    assert len(expected) == len(r) > 0
    d = np.abs(r.q[:, None, :] - expected[None]).max(axis=2)
    assert np.all(d.min(axis=1) < 1e-9) and np.all(d.min(axis=0) < 1e-9)


def test_cost_is_the_weighted_sum_of_its_terms_and_weights_change_the_ranking(ik):
    T = GOALS.T_world_tcp[3]
    r = ik.solve(T, HOME)
    np.testing.assert_allclose(r.cost, r.joint_distance + r.proximity + r.area_penalty)
    np.testing.assert_allclose(r.proximity, 1 / r.clearance_m)
    np.testing.assert_allclose(r.area_penalty, 1 / r.triangle_area_m2)
    dq = r.q - HOME
    w = np.array([0.1, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(r.joint_distance, np.sqrt((w * dq * dq).sum(1)))
    near = GantryIK(SPEC, weights=IKWeights(proximity=0.0, area=0.0), backend=ik.backend).solve(
        T, HOME
    )
    assert near.best is not None
    assert near.joint_distance[0] == pytest.approx(r.joint_distance.min())
    roomy = GantryIK(SPEC, weights=IKWeights(joint=0.0, proximity=0.0), backend=ik.backend).solve(
        T, HOME
    )
    assert roomy.triangle_area_m2[0] == pytest.approx(r.triangle_area_m2.max())


def test_current_configuration_is_found_at_zero_joint_distance(ik):
    r = ik.solve(fk_tcp(SPEC, HOME), HOME)
    assert r.joint_distance.min() == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(r.q[np.argmin(r.joint_distance)], HOME, atol=1e-9)


def test_home_passes_the_filters_and_points_the_socket_down_over_the_pack(ik):
    assert ik.is_valid(HOME)
    T = fk_tcp(SPEC, HOME)
    assert T[2, 2] == pytest.approx(-1.0, abs=1e-6)
    c = SPEC.battery.placement.position
    assert T[0, 3] == pytest.approx(c.x, abs=1e-3) and T[1, 3] == pytest.approx(c.y, abs=1e-3)
    assert 0.0 < T[2, 3] - COVER_TOP <= 0.2


def test_task_poses_over_the_whole_cover_are_reachable(ik):
    """Fasteners on the cover and approach poses 1..15 cm above, socket down, any turn about the
    socket axis, from home: the paper's filters leave solutions everywhere on the cover."""
    L, W, _ = SPEC.battery.size_m
    cx = SPEC.battery.placement.position.x
    xs = np.linspace(cx - L / 2 + 0.03, cx + L / 2 - 0.03, 9)
    ys = np.linspace(-W / 2 + 0.03, W / 2 - 0.03, 5)
    Ts = [
        socket_down(x, y, COVER_TOP + h, yaw)
        for x in xs
        for y in ys
        for h in (0.0, 0.01, 0.15)
        for yaw in (0.0, 1.5, -2.5)
    ]
    res = ik.solve_batch(np.array(Ts), HOME)
    assert res.found.all(), np.array(Ts)[~res.found][:, :3, 3]


@pytest.mark.parametrize(
    "T",
    [
        socket_down(1.05, 0.0, 0.0),  # under the table, out of reach
        socket_down(6.0, 0.0, 1.0),  # beyond the rail's end
        socket_down(1.05, 2.5, 1.0),  # far to the side
        translation(1.05, 0.0, 2.4),  # above the plate, socket up: wrist above the plate
    ],
)
def test_unreachable_gives_empty_not_an_exception(ik, T):
    r = ik.solve(T, HOME)
    assert len(r) == 0 and not r and r.best is None
    assert r.candidates == 168
    b = ik.solve_batch(T[None], HOME)
    assert not b.found[0] and np.isnan(b.best[0]).all()


def test_singular_pose_gives_empty(ik):
    """A pose that is shoulder-singular from the only gantry candidate: no solution at all."""
    one = GantryIK(SPEC, gantry_offsets_m=(0.0,), backend=ik.backend)
    a2, a3, d5 = SPEC.arm.dh[1].a, SPEC.arm.dh[2].a, SPEC.arm.dh[4].d
    t2 = 1.2
    t3 = math.acos(-(a2 * math.cos(t2) - 0.05) / a3) - t2
    t4 = math.asin(-0.05 / d5) - t2 - t3
    q = np.array([1.0, 0.1, t2, t3, t4, 0.8, 0.0])
    r = one.solve(fk_tcp(SPEC, q), q)
    assert len(r) == 0


def test_batch_equals_single_including_clamped_candidates(ik):
    idx = range(0, 300, 13)
    T = GOALS.T_world_tcp[list(idx)]
    q_cur = np.tile(HOME, (len(T), 1))
    q_cur[:, 0] = np.linspace(0.0, 2.1, len(T))  # ends of travel: clamped, de-duplicated
    b = ik.solve_batch(T, q_cur, chunk=5)
    for j in range(len(T)):
        r = ik.solve(T[j], q_cur[j])
        rb = b.result(j)
        assert len(rb) == len(r)
        np.testing.assert_allclose(rb.q, r.q, atol=1e-12)
        np.testing.assert_allclose(rb.cost, r.cost, rtol=1e-12)
        np.testing.assert_allclose(rb.manipulability, r.manipulability, rtol=1e-12)
        np.testing.assert_array_equal(rb.family, r.family)
        assert rb.candidates == r.candidates == 8 * len(r.gantry_candidates_m)
        np.testing.assert_allclose(rb.gantry_candidates_m, r.gantry_candidates_m)
    assert b.candidates[0] == 8 * 11  # at q0 = 0: 0.0 .. 1.0
    assert b.candidates[len(T) // 2] == 168


def test_stricter_filters_give_subsets(ik):
    T = GOALS.T_world_tcp[20]
    base = ik.solve(T, HOME)
    strict = GantryIK(
        SPEC,
        filters=IKFilters(min_clearance_m=0.72, min_triangle_area_m2=0.12),
        backend=ik.backend,
    )
    s = strict.solve(T, HOME)
    assert len(s) < len(base)
    assert np.all(s.clearance_m >= 0.72) and np.all(s.triangle_area_m2 >= 0.12)
    d = np.abs(s.q[:, None] - base.q[None]).max(axis=2)
    assert np.all(d.min(axis=1) < 1e-12)


def test_vertical_clearance_judges_the_pose_as_a_whole(ik):
    vert = GantryIK(SPEC, filters=IKFilters(clearance="vertical"), backend=ik.backend)
    plate_z = SPEC.gantry.origin.position.z
    reach = SPEC.tool.reach_m
    # socket down: the wrist centre is reach above the TCP; 0.65 m below the plate is the limit
    z_ok = plate_z - 0.65 - reach - 0.01
    r = vert.solve(socket_down(1.05, 0.1, z_ok), HOME)
    assert len(r) and np.allclose(r.clearance_m, r.clearance_m[0])
    assert len(vert.solve(socket_down(1.05, 0.1, z_ok + 0.03), HOME)) == 0
    # the Euclidean default still finds gantry positions that keep the wrist 0.65 m away
    assert len(ik.solve(socket_down(1.05, 0.1, z_ok + 0.03), HOME)) > 0


@pytest.mark.parametrize(
    ("T", "message"),
    [
        (np.full((4, 4), np.nan), "NaN or inf"),
        (np.eye(3), r"shape \(4, 4\)"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "not a rigid transform"),
        (np.diag([-1.0, 1.0, 1.0, 1.0]), "not a rigid transform"),  # reflection
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "not a rigid transform"),
    ],
)
def test_malformed_poses_are_refused(ik, T, message):
    with pytest.raises(KinematicsError, match=message):
        ik.solve(T, HOME)
    if T.shape == (4, 4):
        batch = np.stack([fk_tcp(SPEC, HOME), T])
        with pytest.raises(KinematicsError, match=r"T_world_tcp\[1\]"):
            ik.solve_batch(batch, HOME)


@pytest.mark.parametrize("q", [np.zeros(6), np.full(7, np.nan), np.zeros((2, 7))])
def test_malformed_current_configuration_is_refused(ik, q):
    with pytest.raises(KinematicsError, match="q_current"):
        ik.solve(fk_tcp(SPEC, HOME), q)


def test_gantry_candidates_are_the_21_offsets_clamped_to_travel(ik):
    np.testing.assert_allclose(ik.gantry_candidates(1.05), 1.05 + np.arange(-10, 11) * 0.1)
    c = ik.gantry_candidates(1.7)
    assert c[0] == pytest.approx(0.7) and c[-1] == 2.1 and len(c) == 15
    assert np.all(np.diff(c) > 0)


def test_bad_weights_and_filters_are_refused():
    with pytest.raises(KinematicsError, match="joint_weights"):
        IKWeights(joint_weights=(1.0,))
    with pytest.raises(KinematicsError, match="proximity"):
        IKWeights(proximity=-1.0)
    with pytest.raises(KinematicsError, match="clearance"):
        IKFilters(clearance="sideways")  # type: ignore[arg-type]
    with pytest.raises(KinematicsError, match="min_triangle_area_m2"):
        IKFilters(min_triangle_area_m2=0.0)
    with pytest.raises(KinematicsError, match="gantry_offsets_m"):
        GantryIK(SPEC, gantry_offsets_m=())
