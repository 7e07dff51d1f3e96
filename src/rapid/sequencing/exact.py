"""Exact task ordering by Held–Karp dynamic programming (the test baseline for n <= 12).

`dp[S, j]` is the cheapest route from the depot (node 0) through the task set `S` (a bit mask over
tasks 1..n) ending at task j. Layers of equal |S| are relaxed at once with numpy: O(2^n n^2) time,
O(2^n n) memory.
"""

from __future__ import annotations

import numpy as np

from rapid.errors import ValidationError
from rapid.sequencing.costs import check_cost_matrix

__all__ = ["HELD_KARP_MAX_TASKS", "held_karp"]

HELD_KARP_MAX_TASKS = 16  # 2^16 x 16 doubles = 8 MiB; beyond that use a heuristic solver


def held_karp(W: np.ndarray, closed: bool = False) -> tuple[list[int], float]:
    """The optimal route over cost matrix `W` `(n + 1, n + 1)` with node 0 as depot.

    Returns `(order, cost)`: `order` the task nodes `1..n` in visiting order, `cost` the route's
    cost (open path from the depot, or closed tour back to it when `closed`).
    """
    W = check_cost_matrix(W)
    n = W.shape[0] - 1
    if n > HELD_KARP_MAX_TASKS:
        raise ValidationError(
            f"Held–Karp is exponential; {n} tasks exceed its limit of {HELD_KARP_MAX_TASKS}. "
            "Use solver='lkh' or 'ortools'.",
            path="W",
        )
    if n == 0:
        return [], 0.0
    D = W[1:, 1:]  # task-to-task costs, task k at index k - 1
    full = (1 << n) - 1
    dp = np.full((1 << n, n), np.inf)
    parent = np.full((1 << n, n), -1, dtype=np.int64)
    single = 1 << np.arange(n)
    dp[single, np.arange(n)] = W[0, 1:]

    masks = np.arange(1 << n)
    popcount = np.zeros(1 << n, dtype=np.int64)
    for k in range(n):
        popcount += (masks >> k) & 1
    bits = ((masks[:, None] >> np.arange(n)) & 1).astype(bool)  # (2^n, n)

    for size in range(1, n):
        layer = masks[popcount == size]  # (M,)
        # cand[m, j, k] = dp[S_m, j] + D[j, k]; only j in S and k not in S are meaningful.
        cand = dp[layer][:, :, None] + D[None, :, :]
        best_j = np.argmin(cand, axis=1)  # (M, n) over j
        best = np.take_along_axis(cand, best_j[:, None, :], axis=1)[:, 0, :]
        free = ~bits[layer]  # (M, n): k not in S
        m_idx, k_idx = np.nonzero(free & np.isfinite(best))
        new_masks = layer[m_idx] | (1 << k_idx)
        vals = best[m_idx, k_idx]
        # Several (S, k) pairs map to distinct (S | k, k) cells: no collisions within a layer.
        improve = vals < dp[new_masks, k_idx]
        dp[new_masks[improve], k_idx[improve]] = vals[improve]
        parent[new_masks[improve], k_idx[improve]] = best_j[m_idx[improve], k_idx[improve]]

    final = dp[full] + (W[1:, 0] if closed else 0.0)
    last = int(np.argmin(final))
    cost = float(final[last])
    order = []
    mask = full
    while last >= 0:
        order.append(last + 1)
        prev = int(parent[mask, last])
        mask ^= 1 << last
        last = prev
    order.reverse()
    return order, cost
