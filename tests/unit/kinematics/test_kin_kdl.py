"""KDL NR_JL baseline: the Python re-implementation's FK / Jacobian, convergence, limits, restarts,
and its agreement with the Orocos KDL C++ library (PyKDL) from the same seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.geometry import rot_x, rot_y, rot_z
from rapid.kinematics import GantryIK, fk_tcp, jacobian
from rapid.kinematics.bench import sample_goal_poses
from rapid.kinematics.kdl_baseline import (
    KDL_EPS,
    KDL_MAXITER,
    KdlNrJlSolver,
    OrocosKdlSolver,
    _rotvec,
    make_kdl_solver,
    orocos_kdl_available,
)

SPEC = CellSpec.default()
KDL = KdlNrJlSolver(SPEC)
HOME = SPEC.q_home()


def test_defaults_are_kdls():
    assert (KDL_EPS, KDL_MAXITER) == (1e-6, 100)
    assert (KDL.eps, KDL.maxiter, KDL.pinv_eps) == (1e-6, 100, 1e-5)


def test_own_fk_and_jacobian_equal_the_packages():
    rng = np.random.default_rng(0)
    for q in rng.uniform(SPEC.q_lower, SPEC.q_upper, (20, 7)):
        np.testing.assert_allclose(KDL.fk(q), fk_tcp(SPEC, q), atol=1e-14)
        np.testing.assert_allclose(KDL.jacobian(q), jacobian(SPEC, q), atol=1e-14)


@pytest.mark.parametrize(
    "R",
    [
        np.eye(3),
        rot_x(0.3)[:3, :3],
        (rot_z(2.0) @ rot_y(-1.1))[:3, :3],
        rot_x(math.pi)[:3, :3],
        rot_y(math.pi)[:3, :3],
        (rot_z(0.7) @ rot_x(math.pi) @ rot_z(-0.7))[:3, :3],
        rot_z(math.pi - 1e-9)[:3, :3],
    ],
)
def test_rotvec_inverts_the_exponential(R):
    from scipy.spatial.transform import Rotation

    w = np.array(_rotvec(R.tolist()))
    assert np.linalg.norm(w) <= math.pi + 1e-9
    np.testing.assert_allclose(Rotation.from_rotvec(w).as_matrix(), R, atol=1e-8)


def test_converges_from_a_nearby_seed_within_eps():
    q_goal = HOME + np.array([0.1, 0.1, -0.1, 0.1, 0.1, -0.1, 0.1])
    T = fk_tcp(SPEC, q_goal)
    q, conv, it = KDL.solve(T, HOME)
    assert conv and 0 < it < 20
    err = np.abs(fk_tcp(SPEC, q) - T)
    assert err[:3, 3].max() < 1e-6


def test_stays_within_joint_limits_and_reports_failure():
    """A goal reachable only far away in joint space from a bad seed: clamped, never outside."""
    T = fk_tcp(SPEC, HOME)
    seed = SPEC.q_upper.copy()
    seed[0] = 0.0
    q, conv, it = KDL.solve(T, seed)
    assert SPEC.within_limits(q)
    if not conv:
        assert it == KDL_MAXITER


def test_restarts_are_seeded_and_stop_at_the_first_accepted():
    ik = GantryIK(SPEC)
    T = fk_tcp(SPEC, HOME + np.array([0.6, 0.5, 0.4, -0.3, 0.6, 0.5, -0.4]))
    a = KDL.solve_restarts(T, HOME, seeds=20, rng=np.random.default_rng(4), accept=ik.is_valid)
    b = KDL.solve_restarts(T, HOME, seeds=20, rng=np.random.default_rng(4), accept=ik.is_valid)
    assert a.attempts == b.attempts and a.iterations == b.iterations
    np.testing.assert_array_equal(a.q, b.q)
    if a.success:
        assert ik.is_valid(a.q)
        assert np.abs(fk_tcp(SPEC, a.q) - T)[:3, 3].max() < 1e-6
        assert a.attempts <= 20


def test_accept_rejects_converged_solutions():
    T = fk_tcp(SPEC, HOME)
    r = KDL.solve_restarts(T, HOME, seeds=3, rng=np.random.default_rng(0), accept=lambda q: False)
    assert r.converged and not r.success and r.attempts == 3


def test_bad_arguments():
    with pytest.raises(KinematicsError):
        KdlNrJlSolver(SPEC, eps=0.0)
    with pytest.raises(KinematicsError, match="rng"):
        KDL.solve_restarts(fk_tcp(SPEC, HOME), HOME, seeds=5)
    with pytest.raises(KinematicsError, match="seeds"):
        KDL.solve_restarts(fk_tcp(SPEC, HOME), HOME, seeds=0)


def test_unknown_backend_is_refused():
    with pytest.raises(KinematicsError, match="backend"):
        make_kdl_solver(SPEC, "trac-ik")
    assert isinstance(make_kdl_solver(SPEC, "python"), KdlNrJlSolver)


def test_filter_checks_are_not_timed():
    """The baseline gets its validity checks for free: a slow accept does not add to time_s."""
    import time

    T = fk_tcp(SPEC, HOME)

    checks = []

    def slow_reject(q):
        checks.append(q)
        time.sleep(0.02)
        return False

    t0 = time.perf_counter()
    r = KDL.solve_restarts(T, HOME, seeds=3, rng=np.random.default_rng(0), accept=slow_reject)
    wall = time.perf_counter() - t0
    assert r.converged and not r.success and checks
    # each check slept at least 20 ms, all of it outside time_s, whatever the machine's load (a
    # bound on time_s alone failed on a loaded host, where the solving itself took 54 ms)
    assert wall - r.time_s >= 0.02 * len(checks)


needs_pykdl = pytest.mark.skipif(
    not orocos_kdl_available(),
    reason="PyKDL not installed (Debian python3-pykdl; make setup links it into the venv)",
)


@needs_pykdl
def test_orocos_chain_fk_equals_the_packages():
    kdl = OrocosKdlSolver(SPEC)
    assert isinstance(make_kdl_solver(SPEC, "auto"), OrocosKdlSolver)
    for q in np.random.default_rng(1).uniform(SPEC.q_lower, SPEC.q_upper, (20, 7)):
        np.testing.assert_allclose(kdl.fk(q), fk_tcp(SPEC, q), atol=1e-12)


@needs_pykdl
def test_python_reimplementation_agrees_with_orocos_kdl():
    """Same seed, same goals: the re-implementation converges where the C++ library does and to
    the same configuration; only long, chaotic iterations (rounding amplified) may part ways."""
    kdl = OrocosKdlSolver(SPEC)
    goals = sample_goal_poses(SPEC, 120, np.random.default_rng(5))
    conv_py = conv_c = short = 0
    for T in goals.T_world_tcp:
        q_py, ok_py, it = KDL.solve(T, HOME)
        q_c, ok_c, _ = kdl.solve(T, HOME)
        conv_py += ok_py
        conv_c += ok_c
        if ok_c:
            assert SPEC.within_limits(q_c)
            assert np.abs(fk_tcp(SPEC, q_c) - T)[:3, 3].max() < 1e-6
        if ok_py and it <= 15:
            short += 1
            assert ok_c
            np.testing.assert_allclose(q_c, q_py, atol=1e-5)
    assert short > 80
    assert abs(conv_py - conv_c) <= 2


@needs_pykdl
def test_orocos_restarts_reach_every_goal_and_respect_the_filters():
    kdl = OrocosKdlSolver(SPEC)
    ik = GantryIK(SPEC)
    goals = sample_goal_poses(SPEC, 20, np.random.default_rng(6))
    for T in goals.T_world_tcp:
        r = kdl.solve_restarts(T, HOME, seeds=50, rng=np.random.default_rng(0), accept=ik.is_valid)
        assert r.success and r.iterations is None and 1 <= r.attempts <= 50
        assert ik.is_valid(r.q)
        assert np.abs(fk_tcp(SPEC, r.q) - T)[:3, 3].max() < 1e-6


def test_orocos_backend_without_pykdl_says_how_to_get_it(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pykdl(name, *args, **kwargs):
        if name == "PyKDL":
            raise ImportError("No module named 'PyKDL'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pykdl)
    assert not orocos_kdl_available()
    with pytest.raises(KinematicsError, match="python3-pykdl"):
        OrocosKdlSolver(SPEC)
    assert isinstance(make_kdl_solver(SPEC, "auto"), KdlNrJlSolver)
