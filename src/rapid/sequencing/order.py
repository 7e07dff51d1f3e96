"""Order the tasks of a step: a TSP over task poses with the robot's configuration as depot.

The route is an **open path** by default: it starts at the depot (the robot's current or home
configuration) and ends at the last task, because the next step starts from wherever this one ends
(the executor passes the robot's configuration then as the next depot). `closed=True` adds the
return to the depot (the paper's Hamiltonian circuit). `rapid bench tsp` measures open paths.

Solvers (`SOLVERS`): `"lkh"` (LKH-3 via elkai, the default: on the 68 top-cover fasteners it
finds the optimal tour in a few ms, see docs/BENCHMARKS.md), `"ortools"` (OR-Tools routing with
guided local search for `time_limit_s`, the paper's), `"nearest"` (greedy baseline), `"exact"`
(Held–Karp, up to 16 tasks).
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from rapid.errors import ValidationError
from rapid.sequencing.costs import (
    JOINT_WEIGHTS,
    check_cost_matrix,
    euclidean_matrix,
    joint_matrix,
    route_cost,
)
from rapid.sequencing.exact import HELD_KARP_MAX_TASKS, held_karp
from rapid.sequencing.lkh import solve_lkh
from rapid.sequencing.nearest import nearest_neighbour
from rapid.sequencing.ortools_solver import solve_ortools
from rapid.sequencing.parts import looks_like_parts, part_tcp_poses

if TYPE_CHECKING:
    from rapid.cell.spec import CellSpec

__all__ = [
    "SOLVERS",
    "COSTS",
    "DEFAULT_SOLVER",
    "DEFAULT_ORTOOLS_TIME_LIMIT_S",
    "Solver",
    "Cost",
    "TaskOrder",
    "order_matrix",
    "order_tasks",
]

Solver = Literal["lkh", "ortools", "nearest", "exact"]
Cost = Literal["euclidean", "joint"]
SOLVERS: tuple[str, ...] = ("lkh", "ortools", "nearest", "exact")
COSTS: tuple[str, ...] = ("euclidean", "joint")
DEFAULT_SOLVER: Solver = "lkh"
DEFAULT_ORTOOLS_TIME_LIMIT_S = 1.0
_EXACT_BELOW = 4  # heuristics hand problems of <= 3 tasks to Held–Karp (LKH needs >= 3 nodes)


@dataclass(frozen=True)
class TaskOrder:
    """A task order. Unpacks as `order, length = order_tasks(...)`.

    - `order`: indices into the targets given, in visiting order (a permutation of `0..n-1`);
    - `length`: the route's cost: depot -> targets[order[0]] -> ... -> targets[order[-1]]
      (-> depot when `closed`), in m for `cost="euclidean"`, in the units of `d_J` for `"joint"`;
    - `solver`, `cost`, `closed`: how it was obtained; `solve_s`: wall time of the solver [s].
    """

    order: tuple[int, ...]
    length: float
    solver: str
    cost: str
    closed: bool
    solve_s: float

    def __iter__(self) -> Iterator:
        yield self.order
        yield self.length


def order_matrix(
    W: np.ndarray,
    *,
    solver: Solver = DEFAULT_SOLVER,
    closed: bool = False,
    time_limit_s: float | None = None,
    seed: int = 1,
    cost_name: str = "matrix",
) -> TaskOrder:
    """Order tasks given any cost matrix `W` `(n + 1, n + 1)`: node 0 the depot, node k task k-1.

    The hook for custom costs (asymmetric allowed). `time_limit_s`: OR-Tools' search time
    (default `DEFAULT_ORTOOLS_TIME_LIMIT_S`), an optional cap for LKH, ignored otherwise. `seed`:
    LKH's random seed. `order` in the result indexes tasks from 0.
    """
    W = check_cost_matrix(W)
    if solver not in SOLVERS:
        raise ValidationError(f"unknown solver {solver!r}; choose one of {SOLVERS}", path="solver")
    if time_limit_s is not None and not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValidationError(
            f"must be a positive number, got {time_limit_s!r}", path="time_limit_s"
        )
    n = W.shape[0] - 1
    if solver == "exact" and n > HELD_KARP_MAX_TASKS:
        raise ValidationError(
            f"solver 'exact' handles at most {HELD_KARP_MAX_TASKS} tasks, got {n}", path="solver"
        )
    t0 = time.perf_counter()
    if solver == "nearest":
        nodes = nearest_neighbour(W)
    elif solver == "exact" or n < _EXACT_BELOW:
        nodes, _ = held_karp(W, closed=closed)
    elif solver == "lkh":
        nodes = solve_lkh(W, closed, seed=seed, time_limit_s=time_limit_s)
    else:
        limit = DEFAULT_ORTOOLS_TIME_LIMIT_S if time_limit_s is None else time_limit_s
        nodes = solve_ortools(W, closed, time_limit_s=limit)
    solve_s = time.perf_counter() - t0
    if sorted(nodes) != list(range(1, n + 1)):  # pragma: no cover - a solver bug, never input
        raise RuntimeError(f"solver {solver!r} returned {nodes}, not a permutation of 1..{n}")
    return TaskOrder(
        order=tuple(k - 1 for k in nodes),
        length=route_cost(W, nodes, closed),
        solver=solver,
        cost=cost_name,
        closed=closed,
        solve_s=solve_s,
    )


def _positions(targets: np.ndarray, what: str) -> np.ndarray:
    if targets.ndim == 2 and targets.shape[1] == 3:
        p = targets
    elif targets.ndim == 3 and targets.shape[1:] == (4, 4):
        p = targets[:, :3, 3]
    else:
        raise ValidationError(
            f"need positions (n, 3) or poses (n, 4, 4) [m], got shape {targets.shape}", path=what
        )
    bad = np.flatnonzero(~np.isfinite(targets).all(axis=tuple(range(1, targets.ndim))))
    if len(bad):
        raise ValidationError("is not finite", path=f"{what}[{int(bad[0])}]")
    return p


def _depot_position(depot: np.ndarray, spec: CellSpec | None) -> np.ndarray:
    if not np.all(np.isfinite(depot)):
        raise ValidationError(f"is not finite: {depot.tolist()}", path="depot")
    if depot.shape == (3,):
        return depot
    if depot.shape == (4, 4):
        return depot[:3, 3]
    if depot.shape == (7,):
        from rapid.cell.spec import CellSpec
        from rapid.kinematics.fk import fk_tcp

        return fk_tcp(spec or CellSpec.default(), depot)[:3, 3]
    raise ValidationError(
        "need a TCP position (3,), a pose T_world_tcp (4, 4) or a configuration q (7,), "
        f"got shape {depot.shape}",
        path="depot",
    )


def order_tasks(
    targets: Sequence | np.ndarray,
    depot: Sequence | np.ndarray,
    *,
    solver: Solver = DEFAULT_SOLVER,
    cost: Cost = "euclidean",
    closed: bool = False,
    time_limit_s: float | None = None,
    seed: int = 1,
    spec: CellSpec | None = None,
    configurations: np.ndarray | None = None,
    joint_weights: Sequence[float] = JOINT_WEIGHTS,
) -> TaskOrder:
    """Order tasks as a TSP from the depot. Frames: targets and depot in one frame (`world`).

    - `targets`: task TCP positions `(n, 3)` [m], task poses `T_world_tcp` `(n, 4, 4)`, or plan
      parts (`rapid.plan.models.Part`, poses in `battery`; see `part_tcp_poses`);
    - `depot`: the robot's start: a TCP position `(3,)`, a pose `(4, 4)`, or a configuration
      `q = [gantry_m, j1..j6]` `(7,)` (its TCP from forward kinematics with `spec`, default
      `CellSpec.default()`);
    - `cost="euclidean"`: distances between TCP positions [m] (the paper's);
      `cost="joint"`: the paper's weighted joint distance `d_J` between configurations: the depot
      must be a configuration `(7,)`; task configurations come from `configurations` `(n, 7)` or,
      when omitted, from the closed-form gantry IK's choice for each pose seen from the depot
      (`targets` as poses `(n, 4, 4)` or parts; see `rapid.sequencing.joint.task_configurations`;
      an unreachable task raises `UnreachableError`);
    - `closed`: add the return to the depot (default: open path);
    - `solver`, `time_limit_s`, `seed`: see `order_matrix`.

    Returns a `TaskOrder`; bad input raises `ValidationError` naming the argument at fault.
    """
    if looks_like_parts(targets):
        tgt = part_tcp_poses(targets, spec)
    else:
        tgt = np.asarray(targets, dtype=float)
    if tgt.ndim == 1 and tgt.size == 0:
        tgt = tgt.reshape(0, 3)
    dep = np.asarray(depot, dtype=float)
    if cost not in COSTS:
        raise ValidationError(f"unknown cost {cost!r}; choose one of {COSTS}", path="cost")
    p_tasks = _positions(tgt, "targets")
    if cost == "euclidean":
        p_depot = _depot_position(dep, spec)
        W = euclidean_matrix(np.vstack([p_depot[None, :], p_tasks]))
    else:
        if dep.shape != (7,) or not np.all(np.isfinite(dep)):
            raise ValidationError(
                f"cost='joint' needs the depot as a finite configuration q (7,), got {dep.tolist()}",
                path="depot",
            )
        if configurations is None:
            if tgt.ndim != 3:
                raise ValidationError(
                    "cost='joint' needs task poses (n, 4, 4) for the IK, or `configurations`",
                    path="targets",
                )
            from rapid.sequencing.joint import task_configurations

            q_tasks = task_configurations(tgt, dep, spec=spec)
        else:
            q_tasks = np.asarray(configurations, dtype=float)
            if q_tasks.shape != (len(tgt), 7):
                raise ValidationError(
                    f"need shape ({len(tgt)}, 7), got {q_tasks.shape}", path="configurations"
                )
        W = joint_matrix(np.vstack([dep[None, :], q_tasks]), joint_weights)
    return order_matrix(
        W, solver=solver, closed=closed, time_limit_s=time_limit_s, seed=seed, cost_name=cost
    )
