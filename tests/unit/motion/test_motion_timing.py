"""Time parameterisation: every trajectory respects every speed and acceleration limit."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec, SafetySpec
from rapid.errors import PlanningError
from rapid.motion.timing import limit_ratios, time_parameterize

SPEC = CellSpec.default()


def _paths(rng: np.random.Generator) -> list[np.ndarray]:
    q0 = SPEC.q_home()
    out = [q0 + rng.uniform(-0.6, 0.6, (n, 7)) for n in (2, 3, 6)]
    s = np.linspace(0.0, 1.0, 80)[:, None]
    a, b = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    out.append(q0 + a * s + 0.3 * np.sin(3 * s) * b)  # dense and smooth, like a tracked line
    out.append(np.vstack([q0, q0 + [0.8, 0, 0, 0, 0, 0, 0]]))  # the gantry alone
    return out


def _fd_limits_ok(spec: CellSpec, t: np.ndarray, q: np.ndarray) -> None:
    """Independent check on the samples: finite-difference speeds and accelerations."""
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    assert np.all(np.abs(v) <= spec.qd_max * (1 + 1e-6))
    a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    assert np.all(np.abs(a) <= spec.qdd_max * (1 + 1e-6))


@pytest.mark.parametrize("method", ["toppra", "trapezoid", "auto"])
def test_limits_hold_and_the_path_is_followed(method: str) -> None:
    rng = np.random.default_rng(7)
    for path in _paths(rng):
        traj = time_parameterize(SPEC, path, method=method)
        r = limit_ratios(SPEC, traj)
        assert max(r.values()) <= 1.0 + 1e-9, r
        _fd_limits_ok(SPEC, traj.t_s, traj.q)
        np.testing.assert_array_equal(traj.q[0], path[0])
        np.testing.assert_array_equal(traj.q[-1], path[-1])
        assert np.all(traj.qd[[0, -1]] == 0.0)
        assert traj.t_s[0] == 0.0 and np.all(np.diff(traj.t_s) > 0)
        assert traj.duration_s > 0
        if "trapezoid" in traj.method:
            # rest-to-rest: every vertex is a sample, and every sample lies on the polyline
            for v in path:
                assert np.min(np.abs(traj.q - v).max(axis=1)) < 1e-12


def test_toppra_overshoot_is_corrected_and_beats_rest_to_rest_on_smooth_paths() -> None:
    rng = np.random.default_rng(1)
    smooth = _paths(rng)[3]
    fast = time_parameterize(SPEC, smooth, method="toppra")
    slow = time_parameterize(SPEC, smooth, method="trapezoid")
    assert fast.method.startswith("toppra")
    assert fast.duration_s < 0.5 * slow.duration_s
    # at least one path in the set needed the final scaling (TOPP-RA alone overshoots)
    methods = [time_parameterize(SPEC, p, method="toppra").method for p in _paths(rng)]
    assert any(m.endswith("+scaled") for m in methods)


def test_the_safety_scales_slow_the_motion() -> None:
    path = SPEC.q_home() + np.array([[0.0] * 7, [0.5, 0.4, -0.3, 0.2, 0.1, 0.3, 0.2]])
    slow_spec = SPEC.model_copy(update={"safety": SafetySpec(speed_scale=0.5, accel_scale=0.25)})
    a = time_parameterize(SPEC, path)
    b = time_parameterize(slow_spec, path)
    assert b.duration_s > 1.5 * a.duration_s
    assert max(limit_ratios(slow_spec, b).values()) <= 1.0 + 1e-9
    _fd_limits_ok(slow_spec, b.t_s, b.q)


def test_gantry_only_motion_takes_the_trapezoid_time() -> None:
    # 0.8 m at 1 m/s, 1 m/s^2: accelerate 1 s (0.5 m) ... triangle: 2 * sqrt(0.8 / 1) s
    path = np.vstack([SPEC.q_home(), SPEC.q_home() + [0.8, 0, 0, 0, 0, 0, 0]])
    traj = time_parameterize(SPEC, path, method="trapezoid")
    assert traj.duration_s == pytest.approx(2 * np.sqrt(0.8 / SPEC.qdd_max[0]), rel=1e-4)


def test_a_single_configuration_is_a_zero_length_trajectory() -> None:
    traj = time_parameterize(SPEC, SPEC.q_home()[None])
    assert len(traj) == 1 and traj.duration_s == 0.0
    repeated = time_parameterize(SPEC, np.stack([SPEC.q_home()] * 3))
    assert len(repeated) == 1


def test_joint_trajectory_for_the_devices() -> None:
    traj = time_parameterize(SPEC, _paths(np.random.default_rng(2))[0])
    jt = traj.joint_trajectory()
    assert jt.duration_s == pytest.approx(traj.duration_s)
    np.testing.assert_array_equal(jt.q, traj.q)


@pytest.mark.parametrize(
    ("path", "match"),
    [
        (np.zeros((3, 6)), "shape"),
        (np.zeros((0, 7)), "shape"),
        (np.full((2, 7), np.nan), "NaN"),
    ],
)
def test_malformed_paths_are_rejected(path: np.ndarray, match: str) -> None:
    with pytest.raises(PlanningError, match=match):
        time_parameterize(SPEC, path)
    with pytest.raises(PlanningError, match="method"):
        time_parameterize(SPEC, np.stack([SPEC.q_home(), SPEC.q_home() + 0.1]), method="x")
