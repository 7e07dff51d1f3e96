"""Held–Karp against brute force, and the nearest-neighbour baseline."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rapid.errors import ValidationError
from rapid.sequencing import euclidean_matrix, held_karp, nearest_neighbour, route_cost
from rapid.sequencing.exact import HELD_KARP_MAX_TASKS


def _instance(seed: int, n: int, symmetric: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if symmetric:
        return euclidean_matrix(rng.uniform(-1.0, 1.0, size=(n + 1, 3)))
    W = rng.uniform(0.0, 2.0, size=(n + 1, n + 1))
    np.fill_diagonal(W, 0.0)
    return W


def _brute_force(W: np.ndarray, closed: bool) -> float:
    n = W.shape[0] - 1
    return min(route_cost(W, p, closed) for p in itertools.permutations(range(1, n + 1)))


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("seed", range(6))
def test_held_karp_equals_brute_force(seed: int, symmetric: bool, closed: bool) -> None:
    n = 2 + seed  # 2..7 tasks
    W = _instance(seed, n, symmetric)
    order, cost = held_karp(W, closed=closed)
    assert sorted(order) == list(range(1, n + 1))
    assert cost == pytest.approx(route_cost(W, order, closed), abs=1e-12)
    assert cost == pytest.approx(_brute_force(W, closed), abs=1e-12)


def test_held_karp_open_path_differs_from_closed_tour() -> None:
    # Tasks on a line away from the depot: the open path ends far out, the tour comes back.
    W = euclidean_matrix(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=float))
    assert held_karp(W, closed=False) == ([1, 2, 3], pytest.approx(3.0))
    order, cost = held_karp(W, closed=True)
    assert cost == pytest.approx(6.0)
    assert order in ([1, 2, 3], [3, 2, 1])


def test_held_karp_twelve_tasks_is_optimal_against_every_swap() -> None:
    W = _instance(42, 12, True)
    order, cost = held_karp(W)
    for i, j in itertools.combinations(range(12), 2):  # no pair exchange improves the optimum
        swapped = list(order)
        swapped[i], swapped[j] = swapped[j], swapped[i]
        assert route_cost(W, swapped) >= cost - 1e-12


def test_held_karp_trivial_and_too_large() -> None:
    assert held_karp(np.zeros((1, 1))) == ([], 0.0)
    assert held_karp(np.array([[0.0, 2.0], [3.0, 0.0]]), closed=True) == ([1], 5.0)
    with pytest.raises(ValidationError, match="Held–Karp"):
        held_karp(np.zeros((HELD_KARP_MAX_TASKS + 2,) * 2))


def test_nearest_neighbour_is_greedy() -> None:
    W = _instance(3, 15, True)
    order = nearest_neighbour(W)
    assert sorted(order) == list(range(1, 16))
    here, left = 0, set(range(1, 16))
    for k in order:
        assert W[here, k] == min(W[here, j] for j in left)
        left.remove(k)
        here = k


def test_nearest_neighbour_can_be_suboptimal() -> None:
    # Depot at 0, tasks at -1.1, 1, 2, 3: greedy goes to 1..3 first, then all the way back.
    x = np.array([0.0, -1.1, 1.0, 2.0, 3.0])
    W = np.abs(x[:, None] - x[None, :])
    assert nearest_neighbour(W) == [2, 3, 4, 1]
    assert route_cost(W, nearest_neighbour(W)) == pytest.approx(7.1)
    assert held_karp(W)[1] == pytest.approx(1.1 + 4.1)


@pytest.mark.parametrize(
    ("W", "path"),
    [
        (np.zeros((2, 3)), "W"),
        (np.array([[0.0, np.nan], [1.0, 0.0]]), "W[0][1]"),
        (np.array([[0.0, 1.0], [-1.0, 0.0]]), "W[1][0]"),
        (np.array([[0.0, np.inf], [1.0, 0.0]]), "W[0][1]"),
    ],
)
def test_bad_cost_matrix_is_rejected_with_its_position(W: np.ndarray, path: str) -> None:
    for fn in (held_karp, nearest_neighbour):
        with pytest.raises(ValidationError) as info:
            fn(W)
        assert info.value.path == path
