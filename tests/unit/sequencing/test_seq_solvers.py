"""LKH (elkai) and OR-Tools against the exact optimum; the open-path reduction."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.sequencing import euclidean_matrix, held_karp, nearest_neighbour, route_cost
from rapid.sequencing.lkh import solve_lkh, to_int_matrix
from rapid.sequencing.ortools_solver import solve_ortools


def _euclidean(seed: int, n: int) -> np.ndarray:
    return euclidean_matrix(np.random.default_rng(seed).uniform(0.0, 1.0, size=(n + 1, 3)))


def _asymmetric(seed: int, n: int) -> np.ndarray:
    W = np.random.default_rng(seed).uniform(0.0, 2.0, size=(n + 1, n + 1))
    np.fill_diagonal(W, 0.0)
    return W


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("make", [_euclidean, _asymmetric])
@pytest.mark.parametrize("seed", range(4))
def test_lkh_finds_the_optimum_up_to_12_tasks(seed: int, make, closed: bool) -> None:
    n = 9 + seed  # 9..12
    W = make(seed, n)
    order = solve_lkh(W, closed)
    assert sorted(order) == list(range(1, n + 1))
    assert route_cost(W, order, closed) == pytest.approx(held_karp(W, closed)[1], rel=1e-6)


def test_lkh_needs_integer_scaling() -> None:
    # LKH truncates float weights: edges below 1 would all read as 0. Scaled, they are kept apart.
    W = _euclidean(0, 10) * 0.1
    assert W.max() < 1.0
    M = to_int_matrix(W)
    assert M.dtype == np.int64 and M.max() == 10_000_000
    assert np.allclose(M / M.max(), W / W.max(), atol=1e-7)
    assert route_cost(W, solve_lkh(W)) == pytest.approx(held_karp(W)[1], rel=1e-6)


def test_lkh_open_path_starts_at_the_depot_and_ends_free() -> None:
    # Depot at the left end of a row: the optimal open path walks the row once, left to right.
    x = np.array([0.0, 5.0, 1.0, 4.0, 2.0, 3.0])
    W = euclidean_matrix(np.column_stack([x, np.zeros(6), np.zeros(6)]))
    assert solve_lkh(W) == [2, 4, 5, 3, 1]
    assert route_cost(W, solve_lkh(W)) == pytest.approx(5.0)
    assert route_cost(W, solve_lkh(W, closed=True), closed=True) == pytest.approx(10.0)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_ortools_is_near_optimal_and_never_worse_than_greedy(seed: int, closed: bool) -> None:
    W = _euclidean(seed, 10)
    order = solve_ortools(W, closed, time_limit_s=0.05)
    assert sorted(order) == list(range(1, 11))
    cost = route_cost(W, order, closed)
    assert cost <= route_cost(W, nearest_neighbour(W), closed) + 1e-9
    assert cost <= 1.05 * held_karp(W, closed)[1]


def test_lkh_seed_and_time_limit_are_honoured() -> None:
    W = _euclidean(5, 40)
    a = solve_lkh(W, seed=3, time_limit_s=5.0)
    assert a == solve_lkh(W, seed=3, time_limit_s=5.0)  # deterministic for a seed
    assert sorted(a) == list(range(1, 41))
