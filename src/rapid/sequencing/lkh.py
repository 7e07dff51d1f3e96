"""Task ordering with LKH-3 (Helsgaun's Lin–Kernighan heuristic) through `elkai`.

LKH reads integer weights only (elkai passes floats, LKH truncates them), so costs are scaled to
integers with the largest finite edge at `INT_SCALE_MAX`. An open path from the depot is solved as
a symmetric tour with one dummy node D: `W[D, depot] = 0` and `W[D, task] = C` with
`C > max edge`, which makes every optimal tour run D -> depot -> ... -> last task -> D, so the open
path's cost is the tour's minus C. An asymmetric matrix is solved as an ATSP (with free returns to
the depot for an open path).

`elkai` 2.0.1's `DistanceMatrix.solve_tsp` passes only `RUNS`; this module calls the same entry
point (`elkai._elkai.solve_problem`, LKH parameter text + TSPLIB problem text) to also set `SEED`
and `TIME_LIMIT`.
"""

from __future__ import annotations

import numpy as np

from rapid.sequencing.costs import check_cost_matrix

__all__ = ["INT_SCALE_MAX", "to_int_matrix", "solve_lkh"]

INT_SCALE_MAX = 10_000_000  # largest edge after scaling; tours stay far below 2^31


def to_int_matrix(W: np.ndarray, scale_max: int = INT_SCALE_MAX) -> np.ndarray:
    """`W` scaled so its largest entry is `scale_max`, rounded to int64 (all zero stays zero)."""
    W = np.asarray(W, dtype=float)
    top = float(W.max()) if W.size else 0.0
    scale = scale_max / top if top > 0 else 1.0
    return np.rint(W * scale).astype(np.int64)


def _tsplib(M: np.ndarray, kind: str) -> str:
    rows = "\n".join(" ".join(map(str, r)) for r in M.tolist())
    return (
        f"TYPE : {kind}\nDIMENSION : {M.shape[0]}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
        f"EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n{rows}\nEOF\n"
    )


def _run_lkh(M: np.ndarray, runs: int, seed: int, time_limit_s: float | None) -> list[int]:
    from elkai import _elkai

    kind = "TSP" if np.array_equal(M, M.T) else "ATSP"
    params = f"PROBLEM_FILE = :stdin:\nRUNS = {int(runs)}\nSEED = {int(seed)}\n"
    if time_limit_s is not None:
        params += f"TIME_LIMIT = {float(time_limit_s):.6f}\n"
    tour = _elkai.solve_problem(params, _tsplib(M, kind))
    return [int(t) - 1 for t in tour]  # 0-based cycle, first node not repeated


def _rotate_to(cycle: list[int], node: int) -> list[int]:
    k = cycle.index(node)
    return cycle[k:] + cycle[:k]


def solve_lkh(
    W: np.ndarray,
    closed: bool = False,
    *,
    runs: int = 1,
    seed: int = 1,
    time_limit_s: float | None = None,
) -> list[int]:
    """Order the tasks of cost matrix `W` `(n + 1, n + 1)` (node 0 = depot) with LKH-3.

    `runs` independent LKH runs (the best is kept), `seed` LKH's random seed, `time_limit_s` an
    optional cap on LKH's search (preprocessing excluded). Returns the task nodes `1..n` in
    visiting order. Needs n >= 2 (smaller problems are trivial; see `order_matrix`).
    """
    W = check_cost_matrix(W)
    n = W.shape[0] - 1
    if n < 2:
        raise ValueError("solve_lkh needs at least 2 tasks")
    Wi = to_int_matrix(W)
    symmetric = np.array_equal(Wi, Wi.T)
    if closed:
        cycle = _rotate_to(_run_lkh(Wi, runs, seed, time_limit_s), 0)
        return cycle[1:]
    if not symmetric:
        M = Wi.copy()
        M[1:, 0] = 0  # returning to the depot is free: the tour is an open path plus a 0 edge
        cycle = _rotate_to(_run_lkh(M, runs, seed, time_limit_s), 0)
        return cycle[1:]
    dummy = n + 1
    C = 2 * int(Wi.max()) + 1
    M = np.full((n + 2, n + 2), C, dtype=np.int64)
    M[: n + 1, : n + 1] = Wi
    M[dummy, dummy] = 0
    M[dummy, 0] = M[0, dummy] = 0
    cycle = _rotate_to(_run_lkh(M, runs, seed, time_limit_s), dummy)[1:]
    if cycle[0] != 0:  # the depot sits at the other end of the dummy: walk the tour backwards
        cycle = cycle[::-1]
    if cycle[0] != 0:  # LKH left D away from the depot (never optimal); fall back to a rotation
        cycle = _rotate_to(cycle, 0)
    return cycle[1:]
