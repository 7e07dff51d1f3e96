"""Edge weights of the task-ordering problem.

Every solver works on a square cost matrix `W` over `n + 1` nodes: node 0 is the depot (the robot's
current or home configuration), nodes `1..n` are the tasks in input order. `W[i, j]` is the cost of
moving from node i to node j.

Two costs are built in:

- `euclidean_matrix`: straight-line distance between TCP positions [m] (the paper's weight);
- `joint_matrix`: the paper's weighted joint distance between the configurations the IK chose for
  each node, `d_J(q_a, q_b) = sqrt(sum_i w_i (q_a,i - q_b,i)^2)` with `w = JOINT_WEIGHTS` (gantry
  0.1, arm joints 1.0) [mixed m / rad, dimensionless by convention].

Any other cost plugs in as a precomputed matrix (`rapid.sequencing.order_matrix`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rapid.errors import ValidationError

__all__ = [
    "JOINT_WEIGHTS",
    "euclidean_matrix",
    "joint_matrix",
    "check_cost_matrix",
    "route_cost",
]

# w_1 = 0.1 for the gantry (q[0], metres), 1.0 for the six arm joints (radians): the paper's d_J.
JOINT_WEIGHTS: tuple[float, ...] = (0.1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)


def euclidean_matrix(p_nodes: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances [m] between points `(m, 3)` (any one frame); shape `(m, m)`."""
    p = np.asarray(p_nodes, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValidationError(f"need points of shape (m, 3), got {p.shape}", path="points")
    diff = p[:, None, :] - p[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def joint_matrix(q_nodes: np.ndarray, weights: Sequence[float] = JOINT_WEIGHTS) -> np.ndarray:
    """Pairwise weighted joint distances `d_J` between configurations `(m, 7)`; shape `(m, m)`.

    `q = [gantry_m, j1..j6]`; `weights` (7,) scale the squared differences (default: the paper's
    0.1 for the gantry, 1.0 for each arm joint).
    """
    q = np.asarray(q_nodes, dtype=float)
    w = np.asarray(weights, dtype=float)
    if q.ndim != 2 or q.shape[1] != w.shape[0]:
        raise ValidationError(
            f"need configurations of shape (m, {w.shape[0]}), got {q.shape}", path="configurations"
        )
    if not np.all(np.isfinite(q)):
        raise ValidationError("configurations contain NaN or inf", path="configurations")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValidationError(f"weights must be finite and >= 0, got {w.tolist()}", path="weights")
    diff = q[:, None, :] - q[None, :, :]
    return np.sqrt(np.einsum("ijk,k,ijk->ij", diff, w, diff))


def check_cost_matrix(W: np.ndarray) -> np.ndarray:
    """Validate a cost matrix: square `(n + 1, n + 1)`, n >= 0, finite, >= 0. Returns a float copy."""
    W = np.array(W, dtype=float)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] < 1:
        raise ValidationError(f"cost matrix must be square (n + 1, n + 1), got {W.shape}", path="W")
    bad = np.argwhere(~np.isfinite(W) | (W < 0))
    if len(bad):
        i, j = bad[0]
        raise ValidationError(
            f"cost must be finite and >= 0, got {W[i, j]!r}", path=f"W[{int(i)}][{int(j)}]"
        )
    return W


def route_cost(W: np.ndarray, order: Sequence[int], closed: bool = False) -> float:
    """Cost of the route depot (node 0) -> order[0] -> ... -> order[-1] (-> depot if `closed`).

    `order` holds node indices `1..n` of `W`.
    """
    nodes = np.concatenate(([0], np.asarray(order, dtype=int), [0] if closed else []))
    nodes = nodes.astype(int)
    return float(W[nodes[:-1], nodes[1:]].sum())
