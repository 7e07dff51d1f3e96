"""Task ordering with Google OR-Tools' routing solver (the paper's): guided local search.

Costs are scaled to integers (as for LKH). One vehicle starts at the depot (node 0); for an open
path the arcs back to the depot cost nothing, so the route's cost is the open path's. Guided local
search does not stop by itself: it runs for the whole `time_limit_s`.
"""

from __future__ import annotations

import numpy as np

from rapid.sequencing.costs import check_cost_matrix
from rapid.sequencing.lkh import to_int_matrix

__all__ = ["solve_ortools"]


def solve_ortools(
    W: np.ndarray,
    closed: bool = False,
    *,
    time_limit_s: float = 1.0,
    metaheuristic: str = "GUIDED_LOCAL_SEARCH",
    first_solution: str = "PATH_CHEAPEST_ARC",
) -> list[int]:
    """Order the tasks of cost matrix `W` `(n + 1, n + 1)` (node 0 = depot) with OR-Tools.

    `time_limit_s` caps the search [s]; `metaheuristic` / `first_solution` name members of
    OR-Tools' `LocalSearchMetaheuristic` / `FirstSolutionStrategy`. Returns the task nodes `1..n`
    in visiting order.
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    W = check_cost_matrix(W)
    n = W.shape[0] - 1
    if n == 0:
        return []
    M = to_int_matrix(W)
    if not closed:
        M[:, 0] = 0
    manager = pywrapcp.RoutingIndexManager(n + 1, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(M.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = getattr(
        routing_enums_pb2.FirstSolutionStrategy, first_solution
    )
    params.local_search_metaheuristic = getattr(
        routing_enums_pb2.LocalSearchMetaheuristic, metaheuristic
    )
    params.time_limit.FromMicroseconds(max(1, int(round(time_limit_s * 1e6))))
    solution = routing.SolveWithParameters(params)
    if solution is None:  # pragma: no cover - a TSP always has a first solution
        raise RuntimeError("OR-Tools found no route")
    order: list[int] = []
    index = solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return order
