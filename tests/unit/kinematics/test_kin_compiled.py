"""The compiled (numba) backends give the non-compiled paths' solutions: `GantryIK` the same
families in the same order with every field to rounding, over thousands of poses, filters, weights
and gantry ends; `URAnalyticIK.solve` the pure-Python scalar path's solutions."""

from __future__ import annotations

import math
import pickle
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from rapid.cell.spec import CellSpec  # noqa: E402
from rapid.errors import KinematicsError  # noqa: E402
from rapid.geometry import quat_to_matrix, rot_x, translation  # noqa: E402
from rapid.kinematics import GantryIK, IKFilters, IKWeights, fk_tcp  # noqa: E402
from rapid.kinematics.bench import sample_goal_poses  # noqa: E402
from rapid.kinematics.fk import arm_link_transforms  # noqa: E402
from rapid.kinematics.ur_ik import URAnalyticIK  # noqa: E402

SPEC = CellSpec.default()
HOME = SPEC.q_home()
LO, HI = float(SPEC.q_lower[0]), float(SPEC.q_upper[0])
FLOAT_FIELDS = (
    "cost",
    "joint_distance",
    "proximity",
    "area_penalty",
    "clearance_m",
    "triangle_area_m2",
    "manipulability",
)

CONFIGS = {
    "default": {},
    "weights_strict": {
        "weights": IKWeights(
            joint_weights=(0.5, 2.0, 1.0, 0.3, 1.0, 1.5, 0.7), joint=0.7, proximity=2.0, area=0.3
        ),
        "filters": IKFilters(min_clearance_m=0.7, min_triangle_area_m2=0.05),
    },
    "vertical_not_below": {
        "filters": IKFilters(clearance="vertical", triangle_below_plate=False),
    },
    "offsets_tol": {
        "filters": IKFilters(triangle_below_plate=False, singular_tol=1e-3),
        "gantry_offsets_m": (-0.55, -0.2, 0.0, 0.05, 0.35, 0.8),
    },
    "all_costs_zero": {  # every cost 0: the order is the stable sort's, i.e. the index order
        "weights": IKWeights(joint=0.0, proximity=0.0, area=0.0),
    },
}


def pair(name: str) -> tuple[GantryIK, GantryIK]:
    kw = CONFIGS[name]
    return GantryIK(SPEC, backend="compiled", **kw), GantryIK(SPEC, backend="numpy", **kw)


def random_q_current(rng: np.random.Generator, n: int) -> np.ndarray:
    """Arm joints anywhere in [-pi, pi] or near home; gantry uniform, at or near the travel ends,
    or beyond them (the candidates are then clamped and de-duplicated)."""
    q = np.tile(HOME, (n, 1))
    near = rng.random(n) < 0.5
    q[near, 1:] += rng.normal(0.0, 0.3, (near.sum(), 6))
    q[~near, 1:] = rng.uniform(-math.pi, math.pi, ((~near).sum(), 6))
    ends = np.array([LO, HI, LO + 1e-9, HI - 1e-9, LO + 0.03, HI - 0.07, LO - 0.4, HI + 0.25])
    kind = rng.integers(0, 3, n)
    q[:, 0] = np.where(kind == 0, rng.uniform(LO, HI, n), ends[rng.integers(0, len(ends), n)])
    return q


def assert_same(a, b, where: str = "") -> None:
    """`a` (compiled) equals `b` (numpy): same solutions in the same order, values to rounding."""
    assert len(a) == len(b), where
    np.testing.assert_array_equal(a.family, b.family, err_msg=where)
    np.testing.assert_array_equal(a.gantry_candidates_m, b.gantry_candidates_m, err_msg=where)
    assert a.candidates == b.candidates, where
    assert a.q.shape == b.q.shape == (len(b), 7), where
    np.testing.assert_array_equal(a.q[:, 0], b.q[:, 0], err_msg=where)  # gantry: exact
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-11, err_msg=where)
    for f in FLOAT_FIELDS:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-11, atol=0, err_msg=f)
    assert a.family.dtype == b.family.dtype and a.q.dtype == b.q.dtype == np.float64


@pytest.mark.parametrize("name", list(CONFIGS))
def test_solve_matches_numpy_on_random_goals_and_start_configurations(name):
    comp, ref = pair(name)
    rng = np.random.default_rng([7, len(name)])
    goals = sample_goal_poses(SPEC, 600, rng, tilt_deg=35.0)
    q_cur = random_q_current(rng, len(goals.T_world_tcp))
    found = 0
    for i, T in enumerate(goals.T_world_tcp):
        a, b = comp.solve(T, q_cur[i]), ref.solve(T, q_cur[i])
        assert_same(a, b, f"{name} pose {i}")
        found += len(a) > 0
        if name == "all_costs_zero" and len(a) > 1:
            order = np.searchsorted(a.gantry_candidates_m, a.q[:, 0]) * 8 + a.family
            assert np.all(np.diff(order) > 0)  # ties keep the enumeration order
    assert found > 300  # most goals have solutions from most starts


def test_clamped_and_deduplicated_candidates_match_numpy():
    comp, ref = pair("default")
    goals = sample_goal_poses(SPEC, 40, np.random.default_rng(3))
    for q0 in (LO, LO + 1e-12, 0.05, 1.0, HI - 0.05, HI, HI + 3.0, LO - 3.0):
        q = HOME.copy()
        q[0] = q0
        for T in goals.T_world_tcp:
            a, b = comp.solve(T, q), ref.solve(T, q)
            assert_same(a, b, f"q0 = {q0}")
            assert np.all(np.diff(a.gantry_candidates_m) > 0)
    q = HOME.copy()
    q[0] = HI + 3.0  # every candidate clamps to the end: one left
    assert comp.solve(goals.T_world_tcp[0], q).candidates == 8


def test_every_compiled_solution_reaches_the_goal_to_1e9():
    comp, _ = pair("default")
    goals = sample_goal_poses(SPEC, 400, np.random.default_rng(21), tilt_deg=30.0)
    rows, Ts = [], []
    for T in goals.T_world_tcp:
        r = comp.solve(T, HOME)
        rows.append(r.q)
        Ts.append(np.broadcast_to(T, (len(r), 4, 4)))
    q, T = np.concatenate(rows), np.concatenate(Ts)
    assert len(q) > 20_000
    assert np.abs(fk_tcp(SPEC, q) - T).max() < 1e-9
    ev = comp.evaluate(q)
    assert ev["valid"].all()


@pytest.mark.parametrize("name", ["default", "vertical_not_below", "offsets_tol"])
def test_batch_matches_numpy_batch_and_single(name):
    comp, ref = pair(name)
    rng = np.random.default_rng(5)
    goals = sample_goal_poses(SPEC, 120, rng)
    q_cur = random_q_current(rng, 120)
    a = comp.solve_batch(goals.T_world_tcp, q_cur)
    b = ref.solve_batch(goals.T_world_tcp, q_cur, chunk=7)
    np.testing.assert_array_equal(a.n_valid, b.n_valid)
    np.testing.assert_array_equal(a.candidates, b.candidates)
    np.testing.assert_array_equal(a.family, b.family)
    np.testing.assert_array_equal(a.gantry_candidates_m, b.gantry_candidates_m)  # NaN = NaN
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-11)  # padding NaN in both
    for f in FLOAT_FIELDS:  # padding inf / NaN in both
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-11, atol=0, err_msg=f)
    for i in range(0, 120, 9):
        s = comp.solve(goals.T_world_tcp[i], q_cur[i])
        ra, rb = a.result(i), b.result(i)
        assert len(ra) == len(s) == len(rb)
        np.testing.assert_array_equal(ra.family, s.family)
        np.testing.assert_allclose(ra.q, s.q, atol=1e-11)


def socket_down(x: float, y: float, z: float) -> np.ndarray:
    return translation(x, y, z) @ rot_x(math.pi)


@pytest.mark.parametrize(
    "T",
    [
        socket_down(1.05, 0.0, 0.0),  # under the table
        socket_down(6.0, 0.0, 1.0),  # beyond the rail
        socket_down(1.05, 2.5, 1.0),  # far to the side
        translation(1.05, 0.0, 2.4),  # above the plate, socket up
        socket_down(1e6, -1e6, 1e6),  # absurdly far: nothing overflows into NaN
    ],
)
def test_unreachable_poses_give_empty_results_with_both_backends(T):
    comp, ref = pair("default")
    a, b = comp.solve(T, HOME), ref.solve(T, HOME)
    assert len(a) == 0 and a.best is None and not a
    assert_same(a, b)
    assert a.candidates == 168
    ba = comp.solve_batch(T[None], HOME)
    assert not ba.found[0] and np.isnan(ba.best[0]).all() and ba.candidates[0] == 168


def test_singular_poses_give_empty_results_without_nans():
    """Shoulder-, wrist- and elbow-singular arm configurations at the only gantry candidate."""
    a2, a3, d5 = SPEC.arm.dh[1].a, SPEC.arm.dh[2].a, SPEC.arm.dh[4].d
    t2 = 1.2
    t3 = math.acos(-(a2 * math.cos(t2) - 0.05) / a3) - t2
    t4 = math.asin(-0.05 / d5) - t2 - t3
    shoulder = np.array([1.0, 0.1, t2, t3, t4, 0.8, 0.0])
    wrist = np.array([1.0, 0.3, -1.2, 1.4, -1.8, 0.0, 0.4])  # t5 = 0: joints 4 and 6 aligned
    elbow = np.array([1.0, 0.3, -1.2, 0.0, -1.9, 1.1, 0.4])  # t3 = 0: stretched
    for q in (shoulder, wrist, elbow):
        kw = {"gantry_offsets_m": (0.0,), "filters": IKFilters(triangle_below_plate=False)}
        comp = GantryIK(SPEC, backend="compiled", **kw)
        ref = GantryIK(SPEC, backend="numpy", **kw)
        T = fk_tcp(SPEC, q)
        a, b = comp.solve(T, q), ref.solve(T, q)
        assert_same(a, b)
        # the singular family itself is dropped; whatever else remains is finite and exact
        assert np.isfinite(a.q).all() and np.isfinite(a.manipulability).all()
        assert not np.any(np.abs(a.q - q).max(axis=1) < 1e-6)
        if len(a):
            assert np.abs(fk_tcp(SPEC, a.q) - T).max() < 1e-9


def test_arbitrary_rigid_poses_never_raise_and_agree():
    comp, ref = pair("vertical_not_below")
    rng = np.random.default_rng(99)
    quats = rng.normal(size=(300, 4))
    pos = rng.uniform((-1.0, -2.0, -0.5), (4.0, 2.0, 3.0), (300, 3))
    for qv, p in zip(quats, pos, strict=True):
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(qv / np.linalg.norm(qv))
        T[:3, 3] = p
        a, b = comp.solve(T, HOME), ref.solve(T, HOME)
        assert_same(a, b)
        for f in FLOAT_FIELDS:
            assert np.isfinite(getattr(a, f)).all()


def test_input_forms_are_accepted_like_numpy():
    comp, ref = pair("default")
    T = sample_goal_poses(SPEC, 1, np.random.default_rng(1)).T_world_tcp[0]
    b = ref.solve(T, HOME)
    for T_in, q_in in [
        (T.tolist(), HOME.tolist()),  # nested lists
        (np.asfortranarray(T), HOME),  # not C-contiguous
        (T, HOME[None]),  # (1, 7)
        (T.astype(np.float32).astype(float), HOME),
    ]:
        assert_same(comp.solve(T_in, q_in), ref.solve(T_in, q_in))
    assert len(comp.solve(T, HOME)) == len(b)


@pytest.mark.parametrize(
    ("T", "q", "message"),
    [
        (np.full((4, 4), np.nan), HOME, "NaN or inf"),
        (np.eye(3), HOME, r"shape \(4, 4\)"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), HOME, "not a rigid transform"),
        (np.diag([-1.0, 1.0, 1.0, 1.0]), HOME, "not a rigid transform"),
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), HOME, "not a rigid transform"),
        (np.eye(4), np.zeros(6), "q_current"),
        (np.eye(4), np.full(7, np.inf), "q_current contains NaN"),
        (np.eye(4), np.zeros((2, 7)), "q_current"),
    ],
)
def test_malformed_input_raises_the_same_error(T, q, message):
    comp, ref = pair("default")
    for ik in (comp, ref):
        with pytest.raises(KinematicsError, match=message):
            ik.solve(T, q)


def test_backend_selection(monkeypatch):
    assert GantryIK(SPEC).backend == "compiled"  # auto, numba present
    assert GantryIK(SPEC, backend="numpy").backend == "numpy"
    with pytest.raises(KinematicsError, match="backend"):
        GantryIK(SPEC, backend="fortran")  # type: ignore[arg-type]
    # without numba: auto falls back to numpy, compiled says what to do
    monkeypatch.setitem(sys.modules, "numba", None)
    monkeypatch.delitem(sys.modules, "rapid.kinematics.compiled")
    import rapid.kinematics

    monkeypatch.delattr(rapid.kinematics, "compiled", raising=False)
    assert GantryIK(SPEC).backend == "numpy"
    with pytest.raises(KinematicsError, match="numba"):
        GantryIK(SPEC, backend="compiled")
    assert URAnalyticIK(SPEC.arm).backend == "numpy"
    with pytest.raises(KinematicsError, match="numba"):
        URAnalyticIK(SPEC.arm, backend="compiled")


# ---- the bare 6-DoF closed form ------------------------------------------------------------------
def fk6(q: np.ndarray) -> np.ndarray:
    return arm_link_transforms(SPEC, np.asarray(q, dtype=float))[-1]


def test_ur_solve_compiled_equals_the_python_path():
    comp = URAnalyticIK(SPEC.arm, backend="compiled")
    py = URAnalyticIK(SPEC.arm, backend="numpy")
    assert (comp.backend, py.backend) == ("compiled", "numpy")
    rng = np.random.default_rng(17)
    q = rng.uniform(-math.pi, math.pi, (3000, 6))
    q[::7, 4] = 0.0  # wrist singular
    q[::11, 2] = 0.0  # elbow stretched
    T = fk6(q)
    n = 0
    for i in range(len(T)):
        a, b = comp.solve(T[i]), py.solve(T[i])
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        n += len(a)
    assert n > 15_000
    for i in range(0, len(T), 50):
        la, lb = comp.solve_list(T[i]), py.solve_list(T[i])
        assert [f for f, _ in la] == [f for f, _ in lb]
        for (_, sa), (_, sb) in zip(la, lb, strict=True):
            assert isinstance(sa, tuple) and len(sa) == 6
            np.testing.assert_allclose(sa, sb, rtol=0, atol=1e-12)


def test_ur_solve_compiled_round_trips_and_handles_hostile_input():
    comp = URAnalyticIK(SPEC.arm, backend="compiled")
    py = URAnalyticIK(SPEC.arm, backend="numpy")
    T = fk6(np.array([0.3, -1.2, 1.4, -0.7, 1.1, 0.4]))
    sols = comp.solve(T)
    assert len(sols) == 8 and np.abs(fk6(sols) - T).max() < 1e-9
    np.testing.assert_array_equal(comp.solve(T.tolist()), sols)  # nested lists
    np.testing.assert_array_equal(comp.solve(T[:3]), py.solve(T[:3]))  # (3, 4): Python path
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.3)
    assert comp.solve(far).shape == (0, 6)
    for bad in (np.full((4, 4), np.nan), np.eye(3), [[1, 2], [3, 4]], "pose", None):
        with pytest.raises(KinematicsError):
            comp.solve(bad)
    with pytest.raises(KinematicsError, match="NaN or inf"):
        comp.solve(np.diag([1.0, 1.0, np.inf, 1.0]))
    with pytest.raises(KinematicsError, match="backend"):
        URAnalyticIK(SPEC.arm, backend="fast")  # type: ignore[arg-type]


def test_read_only_inputs_reuse_the_compiled_kernels_and_solvers_pickle():
    from rapid.kinematics import compiled

    comp, ref = pair("default")
    goals = sample_goal_poses(SPEC, 3, np.random.default_rng(2))
    comp.solve(goals.T_world_tcp[0], HOME)
    comp.solve_batch(goals.T_world_tcp, HOME)
    URAnalyticIK(SPEC.arm).solve(np.eye(4))
    before = {f: len(f.signatures) for f in (compiled.solve_one, compiled.solve_many)}
    before[compiled.ur_solve_one] = len(compiled.ur_solve_one.signatures)
    T = goals.T_world_tcp.copy()
    q = HOME.copy()
    T.flags.writeable = q.flags.writeable = False
    assert_same(comp.solve(T[1], q), ref.solve(T[1], q))
    np.testing.assert_array_equal(comp.solve_batch(T, q).n_valid, ref.solve_batch(T, q).n_valid)
    URAnalyticIK(SPEC.arm).solve(T[1])
    after = {f: len(f.signatures) for f in before}
    assert after == before  # no second specialisation compiled for read-only arrays
    clone = pickle.loads(pickle.dumps(comp))
    assert clone.backend == "compiled"
    assert_same(clone.solve(T[2], q), ref.solve(T[2], q))


def test_compiled_atan2_is_within_two_ulp_of_the_library():
    from rapid.kinematics.compiled import atan2

    rng = np.random.default_rng(4)
    y = rng.normal(size=20_000) * 10.0 ** rng.integers(-8, 8, 20_000)
    x = rng.normal(size=20_000) * 10.0 ** rng.integers(-8, 8, 20_000)
    x[:2000] = y[:2000] * rng.choice([-1.0, 1.0], 2000)  # diagonals: the octant edges
    ours = np.array([atan2(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)])
    ref = np.arctan2(y, x)
    assert np.all(np.abs(ours - ref) <= 2 * np.spacing(np.abs(ref)))
    edges = [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0), (1.0, 0.0), (-1.0, 0.0),
             (0.0, 1.0), (0.0, -1.0), (-0.0, -1.0), (1.0, 1.0), (-1.0, -1.0), (1e-300, 1.0),
             (1.0, 1e-300), (3.0, -3.0), (-2.0, 5.0)]  # fmt: skip
    for a, b in edges:
        r = atan2(a, b)
        assert r == math.atan2(a, b) and math.copysign(1.0, r) == math.copysign(
            1.0, math.atan2(a, b)
        )


def test_auto_falls_back_with_a_warning_when_the_kernels_fail_to_load(monkeypatch):
    """numba present but the module cannot load (e.g. no writable cache location)."""
    import rapid.kinematics

    class Broken:
        def find_spec(self, name, path=None, target=None):
            if name == "rapid.kinematics.compiled":
                raise RuntimeError("cannot cache function: no locator available")
            return None

    monkeypatch.delitem(sys.modules, "rapid.kinematics.compiled")
    monkeypatch.delattr(rapid.kinematics, "compiled", raising=False)
    monkeypatch.setattr(sys, "meta_path", [Broken(), *sys.meta_path])
    with pytest.warns(RuntimeWarning, match="no locator"):
        assert GantryIK(SPEC).backend == "numpy"
    with pytest.raises(KinematicsError, match="RuntimeError"):
        GantryIK(SPEC, backend="compiled")
    with pytest.raises(KinematicsError, match="RuntimeError"):
        URAnalyticIK(SPEC.arm, backend="compiled")
