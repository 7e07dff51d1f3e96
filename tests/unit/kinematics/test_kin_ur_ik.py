"""Closed-form UR IK: FK(IK(T)) = T for every solution, completeness, singular / unreachable poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rapid.cell.spec import ArmSpec, CellSpec, DHRow
from rapid.errors import KinematicsError
from rapid.kinematics.fk import arm_link_transforms
from rapid.kinematics.ur_ik import URAnalyticIK, nearest_representatives, ur_ik, ur_ik_batch

SPEC = CellSpec.default()
IK = URAnalyticIK(SPEC.arm)
TOL = 1e-9

angle = st.floats(-math.pi, math.pi, allow_nan=False)
arm_q = st.tuples(angle, angle, angle, angle, angle, angle)


def fk6(q: np.ndarray) -> np.ndarray:
    return arm_link_transforms(SPEC, np.asarray(q, dtype=float))[-1]


def ang_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@settings(max_examples=3000, deadline=None, derandomize=True)
@given(arm_q)
def test_every_solution_reproduces_the_pose_and_the_source_is_found(q):
    q = np.array(q)
    T = fk6(q)
    sols = IK.solve(T)
    assert sols.shape[1] == 6 and len(sols) <= 8
    assert np.all(np.isfinite(sols))
    if len(sols):
        err = np.abs(fk6(sols) - T).max()
        assert err < TOL, err
    # the configuration the pose came from is among the solutions (mod 2 pi), unless it lies in a
    # singular family, which the solver drops by design
    c = SPEC.arm.dh
    x5 = c[1].a * math.cos(q[1]) + c[2].a * math.cos(q[1] + q[2]) + c[4].d * math.sin(q[1:4].sum())
    singular = min(abs(math.sin(q[4])), abs(math.sin(q[2])), abs(x5)) < 1e-5
    if not singular:
        assert len(sols) and ang_diff(sols, q).max(axis=1).min() < 1e-7


@settings(max_examples=1500, deadline=None, derandomize=True)
@given(
    st.tuples(*[st.floats(-1.2, 1.2) for _ in range(3)]),
    st.tuples(*[st.floats(-1, 1) for _ in range(4)]).filter(lambda v: sum(x * x for x in v) > 1e-3),
)
def test_arbitrary_poses_never_raise_and_all_solutions_are_exact(p, quat):
    from rapid.geometry import quat_to_matrix

    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(quat)
    T[:3, 3] = p
    sols = IK.solve(T)
    if len(sols):
        assert np.abs(fk6(sols) - T).max() < TOL
    # the batched path gives the same set, in family order
    qb, valid = IK.solve_batch(T)
    np.testing.assert_allclose(ang_diff(qb[valid], sols), 0.0, atol=1e-12)
    assert np.all(np.isfinite(qb))


def test_batch_matches_scalar_on_many_poses():
    rng = np.random.default_rng(3)
    q = rng.uniform(-math.pi, math.pi, (500, 6))
    T = fk6(q)
    qb, valid = ur_ik_batch(T)
    assert qb.shape == (500, 8, 6) and valid.shape == (500, 8)
    for i in range(len(T)):
        fam = IK.solve_list(T[i])
        assert [f for f, _ in fam] == list(np.flatnonzero(valid[i]))
        for f, sol in fam:
            np.testing.assert_allclose(ang_diff(qb[i, f], np.array(sol)), 0.0, atol=1e-12)
    assert np.abs(fk6(qb[valid]) - np.repeat(T, valid.sum(1), axis=0)).max() < TOL


def test_family_index_is_the_branch_bits():
    """Bit 2: shoulder root, bit 1: wrist root (sign of t5), bit 0: elbow root (sign of t3)."""
    T = fk6(np.array([0.3, -1.2, 1.4, -0.7, 1.1, 0.4]))
    fams = IK.solve_list(T)
    assert len(fams) == 8
    for f, sol in fams:
        t3, t5 = sol[2], sol[4]
        assert (t5 < 0) == bool(f & 2)
        assert (t3 < 0) == bool(f & 1)
    t1_by_shoulder = {f >> 2: round(s[0], 9) for f, s in fams}
    assert t1_by_shoulder[0] != t1_by_shoulder[1]


@pytest.mark.parametrize(
    "q",
    [
        [0.4, -1.0, 1.2, 0.3, 0.0, 0.7],  # wrist: t5 = 0, joints 4 and 6 aligned
        [0.4, -1.0, 1.2, 0.3, math.pi, 0.7],  # wrist: t5 = pi
        [0.4, -1.0, 0.0, 0.3, 1.0, 0.7],  # elbow stretched
    ],
)
def test_singular_families_are_dropped_not_returned_with_nans(q):
    T = fk6(np.array(q))
    sols = IK.solve(T)
    assert np.all(np.isfinite(sols))
    if len(sols):
        assert np.abs(fk6(sols) - T).max() < TOL
        s5 = np.abs(np.sin(sols[:, 4]))
        s3 = np.abs(np.sin(sols[:, 2]))
        assert np.all(s5 > 1e-7) and np.all(s3 > 1e-7)
    qb, valid = IK.solve_batch(T)
    assert np.all(np.isfinite(qb))
    assert valid.sum() == len(sols)


def test_shoulder_singular_pose_gives_empty():
    """Wrist centre in the z0-z1 plane: the two shoulder roots merge and every family is singular."""
    a2, a3, d5 = SPEC.arm.dh[1].a, SPEC.arm.dh[2].a, SPEC.arm.dh[4].d
    # choose t3 so that a2 c2 + a3 c23 = 0.05 m, then t4 so that a2 c2 + a3 c23 + d5 s234 = 0
    t2 = 1.2
    t3 = math.acos(-(a2 * math.cos(t2) - 0.05) / a3) - t2
    s234 = -0.05 / d5
    assert abs(s234) <= 1
    t4 = math.asin(s234) - t2 - t3
    T = fk6(np.array([0.2, t2, t3, t4, 0.8, -0.3]))
    assert IK.solve(T).shape == (0, 6)
    assert not IK.solve_batch(T)[1].any()


@pytest.mark.parametrize(
    "p",
    [
        (2.0, 0.0, 0.3),  # beyond reach
        (0.0, 0.0, 0.0),  # wrist centre inside the d4 cylinder around joint 1
        (0.05, 0.05, 0.5),
    ],
)
def test_unreachable_gives_empty(p):
    T = np.eye(4)
    T[:3, 3] = p
    assert ur_ik(T).shape == (0, 6)
    q, valid = ur_ik_batch(T[None])
    assert not valid.any() and np.all(np.isfinite(q))


@pytest.mark.parametrize(
    "bad",
    [np.full((4, 4), np.nan), np.eye(3), [[1, 2], [3, 4]], "pose", None],
)
def test_malformed_input_raises_kinematics_error(bad):
    with pytest.raises(KinematicsError):
        IK.solve(bad)


def test_batch_rejects_bad_shape_and_nan():
    with pytest.raises(KinematicsError, match=r"\(\.\.\., 4, 4\)"):
        ur_ik_batch(np.eye(3))
    T = np.eye(4)[None].repeat(2, 0)
    T[1, 0, 3] = np.inf
    with pytest.raises(KinematicsError, match="NaN or inf"):
        ur_ik_batch(T)


def test_non_ur_structure_is_refused():
    dh = list(SPEC.arm.dh)
    dh[1] = DHRow(d=0.0, a=-0.4784, alpha=0.3)
    with pytest.raises(KinematicsError, match=r"arm.dh\[1\].alpha"):
        URAnalyticIK(ArmSpec(dh=tuple(dh)))
    dh = list(SPEC.arm.dh)
    dh[4] = DHRow(d=0.11985, a=0.05, alpha=-math.pi / 2)
    with pytest.raises(KinematicsError, match=r"arm.dh\[4\].a"):
        URAnalyticIK(ArmSpec(dh=tuple(dh)))


def test_other_ur_sizes_work():
    """The closed form reads the DH table: a UR5e-sized arm solves exactly too."""
    ur5e = (
        DHRow(d=0.1625, a=0.0, alpha=math.pi / 2),
        DHRow(d=0.0, a=-0.425, alpha=0.0),
        DHRow(d=0.0, a=-0.3922, alpha=0.0),
        DHRow(d=0.1333, a=0.0, alpha=math.pi / 2),
        DHRow(d=0.0997, a=0.0, alpha=-math.pi / 2),
        DHRow(d=0.0996, a=0.0, alpha=0.0),
    )
    spec = CellSpec(arm=ArmSpec(model="UR5e", dh=ur5e))
    q = np.array([0.1, -1.1, 1.3, -0.5, 0.9, 2.0])
    T = arm_link_transforms(spec, q)[-1]
    sols = ur_ik(T, spec.arm)
    assert len(sols) == 8
    assert np.abs(arm_link_transforms(spec, sols)[-1] - T).max() < TOL


def test_nearest_representatives_within_limits():
    lo, hi = SPEC.q_lower[1:], SPEC.q_upper[1:]
    q = np.array([3.0, -3.0, 2.5, 0.1, -0.1, 3.1])
    ref = np.array([-3.0, 3.0, -2.5, 6.0, -6.0, 0.0])
    r, ok = nearest_representatives(q, ref, lo, hi)
    assert ok
    np.testing.assert_allclose(ang_diff(r, q), 0.0, atol=1e-12)
    # 0.1 + 2 pi would be nearer 6.0 but exceeds the 2 pi limit: the in-limit 0.1 is kept
    np.testing.assert_allclose(r, [3.0 - 2 * math.pi, -3.0 + 2 * math.pi, 2.5, 0.1, -0.1, 3.1])
    assert np.all((r >= lo) & (r <= hi))
    # the elbow (+/- pi) cannot move to a representative nearer -2.5: it stays
    assert r[2] == 2.5
