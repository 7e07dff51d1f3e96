"""Geometric Jacobian against finite differences of FK; manipulability closed form vs det(J J^T)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.geometry import rot_z
from rapid.kinematics.fk import forward_kinematics
from rapid.kinematics.jacobian import jacobian, manipulability

SPEC = CellSpec.default()


def rotvec(R: np.ndarray) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))
    if angle < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * angle / (2 * math.sin(angle))


def numeric_jacobian(spec: CellSpec, q: np.ndarray, frame: str, h: float = 1e-6) -> np.ndarray:
    J = np.zeros((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Tp = forward_kinematics(spec, q + dq)[frame]
        Tm = forward_kinematics(spec, q - dq)[frame]
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, i] = rotvec(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return J


q7 = st.tuples(st.floats(0.0, 2.1), *[st.floats(-math.pi, math.pi) for _ in range(6)]).map(np.array)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(q7, st.sampled_from(["tcp", "tool0", "camera", "link3"]))
def test_jacobian_matches_finite_differences(q, frame):
    J = jacobian(SPEC, q, frame=frame)
    np.testing.assert_allclose(J, numeric_jacobian(SPEC, q, frame), atol=2e-7, rtol=0)


def test_jacobian_is_batched():
    rng = np.random.default_rng(0)
    q = rng.uniform(SPEC.q_lower, SPEC.q_upper, (4, 3, 7))
    J = jacobian(SPEC, q)
    assert J.shape == (4, 3, 6, 7)
    np.testing.assert_allclose(J[2, 1], jacobian(SPEC, q[2, 1]), atol=1e-15)
    # the gantry column: pure translation along the rail
    np.testing.assert_allclose(J[..., :, 0], np.broadcast_to([1, 0, 0, 0, 0, 0], (4, 3, 6)))


def test_manipulability_is_independent_of_the_reference_point():
    rng = np.random.default_rng(1)
    q = rng.uniform(SPEC.q_lower, SPEC.q_upper, (50, 7))
    dets = {}
    for frame in ("tcp", "tool0", "camera"):
        J = jacobian(SPEC, q, frame=frame)
        dets[frame] = np.linalg.det(J @ np.swapaxes(J, -1, -2))
    np.testing.assert_allclose(dets["tcp"], dets["tool0"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(dets["tcp"], dets["camera"], rtol=1e-9, atol=1e-15)


def test_closed_form_manipulability_equals_det_of_j_jt():
    rng = np.random.default_rng(2)
    q = rng.uniform(SPEC.q_lower, SPEC.q_upper, (2000, 7))
    J = jacobian(SPEC, q)
    ref = np.sqrt(np.maximum(np.linalg.det(J @ np.swapaxes(J, -1, -2)), 0))
    np.testing.assert_allclose(manipulability(SPEC, q), ref, rtol=1e-9, atol=1e-14)


def test_closed_form_manipulability_with_another_gantry_axis():
    """The closed form takes any rail direction (here rotated 30 deg about z) in the base frame."""
    origin = SPEC.gantry.origin.model_copy(update={})
    T = rot_z(math.radians(30.0))
    spec = SPEC.model_copy(
        update={
            "gantry": SPEC.gantry.model_copy(
                update={"axis": SPEC.gantry.axis.of(T[:3, :3] @ [1.0, 0.0, 0.0]), "origin": origin}
            )
        }
    )
    rng = np.random.default_rng(3)
    q = rng.uniform(spec.q_lower, spec.q_upper, (200, 7))
    J = jacobian(spec, q)
    ref = np.sqrt(np.maximum(np.linalg.det(J @ np.swapaxes(J, -1, -2)), 0))
    np.testing.assert_allclose(manipulability(spec, q), ref, rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize(
    "q_arm",
    [
        [0.3, -1.0, 1.2, 0.4, 0.0, 0.2],  # arm wrist-singular
        [0.3, -1.0, 0.0, 0.4, 0.9, 0.2],  # arm elbow-stretched
        [0.3, -1.0, 0.0, 0.4, 0.0, 0.2],  # both
    ],
)
def test_closed_form_is_exact_at_arm_singularities(q_arm):
    """The arm alone loses rank there; the gantry column usually restores it, and the closed form
    (no divisions) agrees with det(J J^T) instead of producing NaN."""
    q = np.array([1.0, *q_arm])
    J = jacobian(SPEC, q)
    assert np.linalg.matrix_rank(J[:, 1:], tol=1e-9) == 5
    ref = math.sqrt(max(np.linalg.det(J @ J.T), 0.0))
    assert manipulability(SPEC, q) == pytest.approx(ref, rel=1e-9, abs=1e-14)


def test_chain_singularity_where_the_lost_direction_is_normal_to_the_rail():
    """Turn joint 1 until the arm's lost direction is orthogonal to the rail: then the gantry
    cannot make it up and the 7-DoF manipulability is 0 (to rounding), without NaN."""
    q_arm = np.array([0.0, -1.0, 1.2, 0.4, 0.0, 0.2])  # wrist-singular
    J = jacobian(SPEC, np.array([1.0, *q_arm]))
    U, S, _ = np.linalg.svd(J[:, 1:])
    n = U[:, -1]  # left null vector of the arm block
    assert S[-1] < 1e-12
    # joint 1 turns everything about the base z axis (world -z): n's linear part turns with it
    axis_base = (SPEC.gantry.origin.matrix() @ SPEC.T_gantry_urbase())[:3, :3].T @ [1.0, 0, 0]
    best = None
    for t1 in np.linspace(-math.pi, math.pi, 3601):
        c, s_ = math.cos(t1), math.sin(t1)
        lin = np.array([c * n[0] - s_ * n[1], s_ * n[0] + c * n[1], n[2]])
        val = abs(lin @ axis_base)
        best = (val, t1) if best is None or val < best[0] else best
    q_arm[0] = best[1]
    q = np.array([1.0, *q_arm])
    J = jacobian(SPEC, q)
    ref = math.sqrt(max(np.linalg.det(J @ J.T), 0.0))
    mu = manipulability(SPEC, q)
    assert np.isfinite(mu)
    assert mu < 2e-3 and ref < 2e-3  # grid step 0.1 deg away from the exact zero
    assert mu == pytest.approx(ref, rel=1e-6, abs=1e-12)
    assert manipulability(SPEC, np.array([1.0, 0.0, -1.0, 1.2, 0.4, 0.9, 0.2])) > 1e-2


def test_gantry_column_keeps_rank_at_an_arm_shoulder_singularity():
    """A shoulder singularity of the arm alone is not one of the 7-DoF chain: the gantry adds a
    direction. det(J_a) = 0 there, but sqrt(det(J J^T)) stays positive."""
    a2, a3, d5 = SPEC.arm.dh[1].a, SPEC.arm.dh[2].a, SPEC.arm.dh[4].d
    t2 = 1.2
    t3 = math.acos(-(a2 * math.cos(t2) - 0.05) / a3) - t2
    t4 = math.asin(-0.05 / d5) - t2 - t3
    q = np.array([1.0, 0.1, t2, t3, t4, 0.8, 0.0])
    J = jacobian(SPEC, q)
    assert abs(np.linalg.det(J[:, 1:])) < 1e-12
    assert manipulability(SPEC, q) > 1e-3


def test_unknown_frame_is_refused():
    with pytest.raises(KinematicsError, match="frame 'hand'"):
        jacobian(SPEC, SPEC.q_home(), frame="hand")
    with pytest.raises(KinematicsError, match="shape"):
        jacobian(SPEC, np.zeros(6))
