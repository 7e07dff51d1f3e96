"""The integer program that certifies tours optimal, against Held–Karp."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.errors import ValidationError
from rapid.sequencing import euclidean_matrix, held_karp, route_cost
from rapid.sequencing.certify import optimal_route_milp


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_integer_program_equals_held_karp(seed: int, closed: bool) -> None:
    n = 6 + 2 * seed  # 6..12 tasks
    W = euclidean_matrix(np.random.default_rng(seed).uniform(0.0, 1.0, size=(n + 1, 3)))
    order, cost = optimal_route_milp(W, closed)
    assert sorted(order) == list(range(1, n + 1))
    assert cost == pytest.approx(route_cost(W, order, closed), abs=1e-12)
    assert cost == pytest.approx(held_karp(W, closed)[1], abs=1e-9)


def test_clustered_points_need_subtour_cuts() -> None:
    # Two far clusters: the degree-2 relaxation alone returns two triangles; the cut joins them.
    p = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [5, 0, 0], [5.1, 0, 0], [5, 0.1, 0]])
    W = euclidean_matrix(p.astype(float))
    order, cost = optimal_route_milp(W, closed=True)
    assert cost == pytest.approx(held_karp(W, closed=True)[1])


def test_asymmetric_costs_and_time_out() -> None:
    W = np.array(
        [[0, 1, 2, 3, 4], [2, 0, 1, 1, 1], [2, 1, 0, 1, 1], [3, 1, 1, 0, 1], [4, 1, 1, 1, 0]]
    )
    with pytest.raises(ValidationError, match="symmetric"):
        optimal_route_milp(W.astype(float))
    big = euclidean_matrix(np.random.default_rng(0).uniform(0.0, 1.0, size=(200, 3)))
    assert optimal_route_milp(big, time_limit_s=1e-3) is None
