"""The joint-space cost through the closed-form gantry IK."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.errors import UnreachableError
from rapid.kinematics import GantryIK, fk_tcp
from rapid.sequencing import held_karp, joint_matrix, order_tasks
from rapid.sequencing.bench import run_tsp_bench, top_cover_fasteners
from rapid.sequencing.joint import task_configurations


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


@pytest.fixture(scope="module")
def fasteners(spec: CellSpec) -> np.ndarray:
    return top_cover_fasteners(spec)


def test_configurations_are_the_iks_choice_and_reach_the_poses(spec, fasteners) -> None:
    T = fasteners[::7]
    q = task_configurations(T, spec.q_home(), spec=spec)
    assert q.shape == (len(T), 7)
    assert np.all(spec.within_limits(q))
    np.testing.assert_allclose(fk_tcp(spec, q), T, atol=1e-9)
    ik = GantryIK(spec)
    for i in (0, len(T) - 1):
        np.testing.assert_array_equal(q[i], ik.solve(T[i], spec.q_home()).best)


def test_unreachable_task_is_named(spec, fasteners) -> None:
    T = fasteners[:3].copy()
    T[1, 2, 3] = 5.0  # 5 m up: above the gantry plate
    with pytest.raises(UnreachableError, match=r"targets\[1\]"):
        task_configurations(T, spec.q_home(), spec=spec)


def test_joint_order_is_optimal_for_the_joint_cost(spec, fasteners) -> None:
    T = fasteners[::6][:10]
    q_home = spec.q_home()
    joint = order_tasks(T, q_home, cost="joint", spec=spec)
    W = joint_matrix(np.vstack([q_home, task_configurations(T, q_home, spec=spec)]))
    assert joint.cost == "joint"
    assert joint.length == pytest.approx(held_karp(W)[1], rel=1e-6)
    euclid = order_tasks(T, q_home, spec=spec)
    # Ordering by TCP distance is never better in joint space than ordering by joint distance.
    nodes = [0, *(k + 1 for k in euclid.order)]
    assert W[nodes[:-1], nodes[1:]].sum() >= joint.length - 1e-9


def test_bench_with_the_joint_cost_reports_both_units(spec) -> None:
    _, rows = run_tsp_bench(
        12,
        0,
        cost="joint",
        repeats=1,
        ortools_limits_s=(0.05,),
        best_s=0.1,
        best_lkh_runs=2,
        spec=spec,
    )
    assert all(r["cost"] == "joint" for r in rows)
    assert [r["solver"] for r in rows] == [
        "lkh",
        "ortools",
        "nearest",
        "lkh_euclidean",
        "best_known",
    ]
    by = {r["solver"]: r for r in rows}
    assert by["lkh_euclidean"]["tour_m"] <= by["lkh"]["tour_m"] + 1e-9  # shortest TCP path ...
    assert by["lkh_euclidean"]["tour_cost"] >= by["lkh"]["tour_cost"] - 1e-9  # ... not in d_J
    assert rows[-1]["proven_optimal"] is True
    lkh = rows[0]
    assert lkh["gap_to_best"] <= 0.005
    assert lkh["tour_cost"] != pytest.approx(lkh["tour_m"])  # d_J and metres differ
