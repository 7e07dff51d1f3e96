"""Certify a route optimal: the symmetric TSP as an integer program (scipy's HiGHS MILP).

Binary `x_e` per undirected edge, degree 2 at every node, subtour-elimination cuts
`sum_{e in S} x_e <= |S| - 1` added for each component of the incumbent until it is one tour
(Dantzig–Fulkerson–Johnson, cut loop). An open path from the depot gets a dummy node D joined to the
depot by a fixed edge and to every task at cost 0. Used by `rapid bench tsp --certify` to turn "the
best tour known" into "the optimum" where the program solves in time.
"""

from __future__ import annotations

import time

import numpy as np

from rapid.errors import ValidationError
from rapid.sequencing.costs import check_cost_matrix, route_cost
from rapid.sequencing.exact import held_karp

__all__ = ["optimal_route_milp"]


def optimal_route_milp(
    W: np.ndarray, closed: bool = False, *, time_limit_s: float = 60.0
) -> tuple[list[int], float] | None:
    """The optimal route over symmetric `W` `(n + 1, n + 1)` (node 0 = depot), or None when the
    cut loop does not finish within `time_limit_s` [s]. Returns `(order, cost)` like `held_karp`."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_matrix, csr_matrix
    from scipy.sparse.csgraph import connected_components

    W = check_cost_matrix(W)
    if not np.allclose(W, W.T, rtol=0.0, atol=1e-12):
        raise ValidationError("the integer program handles symmetric costs only", path="W")
    n = W.shape[0] - 1
    if n <= 3:
        return held_karp(W, closed)
    m = n + 1 if closed else n + 2  # nodes; the last is the dummy for an open path
    iu, ju = np.triu_indices(m, k=1)
    cost = np.zeros(len(iu))
    real = ju <= n
    cost[real] = W[iu[real], ju[real]]
    lower = np.zeros(len(iu))
    if not closed:
        lower[(iu == 0) & (ju == m - 1)] = 1.0  # depot - dummy is in every tour
    cols = np.arange(len(iu))
    degree = coo_matrix(
        (np.ones(2 * len(iu)), (np.concatenate([iu, ju]), np.concatenate([cols, cols]))),
        shape=(m, len(iu)),
    ).tocsr()
    constraints = [LinearConstraint(degree, 2.0, 2.0)]
    deadline = time.monotonic() + time_limit_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        res = milp(
            cost,
            constraints=constraints,
            integrality=np.ones(len(iu)),
            bounds=Bounds(lower, np.ones(len(iu))),
            options={"time_limit": left},
        )
        if res.status != 0 or res.x is None:
            return None
        chosen = res.x > 0.5
        graph = csr_matrix((np.ones(chosen.sum()), (iu[chosen], ju[chosen])), shape=(m, m))
        n_comp, label = connected_components(graph, directed=False)
        if n_comp == 1:
            break
        for c in range(n_comp):
            inside = label == c
            row = (inside[iu] & inside[ju]).astype(float)[None, :]
            constraints.append(LinearConstraint(row, -np.inf, float(inside.sum() - 1)))
    neighbours: list[list[int]] = [[] for _ in range(m)]
    for a, b in zip(iu[chosen], ju[chosen], strict=True):
        neighbours[a].append(int(b))
        neighbours[b].append(int(a))
    prev, here, walk = (m - 1 if not closed else -1), 0, [0]
    if closed:
        prev = neighbours[0][1]
    while len(walk) < n + 1:
        nxt = neighbours[here][0] if neighbours[here][0] != prev else neighbours[here][1]
        prev, here = here, nxt
        walk.append(here)
    order = walk[1:]
    return order, route_cost(W, order, closed)
