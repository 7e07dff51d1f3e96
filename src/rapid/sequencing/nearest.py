"""Nearest-neighbour task ordering: the greedy baseline."""

from __future__ import annotations

import numpy as np

from rapid.sequencing.costs import check_cost_matrix

__all__ = ["nearest_neighbour"]


def nearest_neighbour(W: np.ndarray) -> list[int]:
    """From the depot (node 0), repeatedly go to the cheapest unvisited task; ties: lowest index.

    `W` is `(n + 1, n + 1)`; returns the task nodes `1..n` in visiting order.
    """
    W = check_cost_matrix(W)
    n = W.shape[0] - 1
    visited = np.zeros(n + 1, dtype=bool)
    visited[0] = True
    here = 0
    order: list[int] = []
    for _ in range(n):
        row = np.where(visited, np.inf, W[here])
        here = int(np.argmin(row))
        visited[here] = True
        order.append(here)
    return order
