"""`rapid bench tsp`: tour length and solve time of the task-ordering solvers on one instance.

Instance (`tsp_instance`): `n = 68` is the Ioniq 5 top cover's fasteners (step `s02` of
`rapid.plan.templates.ioniq5()`), placed in `world` by the cell's battery placement, with the TCP
on each as `rapid.sequencing.parts.part_tcp_poses` puts it; `n < 68` a seeded random subset of them;
`n > 68` seeded uniform random points over the cover's top face (at the fasteners' median height,
TCP pointing down). The depot is the home configuration `spec.q_home()`. Routes are open paths from
the depot (the `rapid.sequencing` default) unless `closed`.

Cost: `"euclidean"` (TCP distance [m], the paper's) or `"joint"` (the paper's weighted joint distance
`d_J` between the IK's configurations, seen from home; see `rapid.sequencing.joint`). Every row
gives `tour_cost` in the cost's units and `tour_m`, the TCP path length [m] of the same route; the
two are equal for the Euclidean cost. Gaps are on `tour_cost`. With a non-Euclidean cost, the row
`lkh_euclidean` is the order LKH gives by TCP distance, judged by that cost.

Every solver runs `repeats` times (LKH with seeds `seed + 1 .. seed + repeats`); rows report the
median tour and the median solve time. The best tour known is the shortest of every tour seen plus
a long OR-Tools run (`best_s`) and a many-run LKH (`best_lkh_runs`); then the integer program of
`rapid.sequencing.certify` (within `certify_s`, 0 skips it) proves it optimal or replaces it by the
optimum (`proven_optimal` on the `best_known` row).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import ValidationError
from rapid.geometry import rot_x
from rapid.sequencing.certify import optimal_route_milp
from rapid.sequencing.costs import euclidean_matrix, joint_matrix, route_cost
from rapid.sequencing.lkh import solve_lkh
from rapid.sequencing.nearest import nearest_neighbour
from rapid.sequencing.order import COSTS, DEFAULT_SOLVER
from rapid.sequencing.ortools_solver import solve_ortools
from rapid.sequencing.parts import part_tcp_poses

__all__ = ["TspInstance", "top_cover_fasteners", "tsp_instance", "run_tsp_bench"]

N_TOP_COVER = 68
TOP_COVER_STEP = "s02"  # the cover fasteners of `rapid.plan.templates.ioniq5()`


@dataclass(frozen=True)
class TspInstance:
    """Task TCP poses `T_world_tasks` (n, 4, 4), the depot configuration `q_depot` (7,) and its TCP
    position `p_world_depot` (3,) [m]."""

    T_world_tasks: np.ndarray
    q_depot: np.ndarray
    p_world_depot: np.ndarray
    source: str

    @property
    def p_world_tasks(self) -> np.ndarray:
        return self.T_world_tasks[:, :3, 3]

    def euclidean(self) -> np.ndarray:
        """`(n + 1, n + 1)` TCP distances [m], node 0 the depot."""
        return euclidean_matrix(np.vstack([self.p_world_depot[None, :], self.p_world_tasks]))

    def matrix(self, cost: str = "euclidean", spec: CellSpec | None = None) -> np.ndarray:
        """The cost matrix, node 0 the depot (`"joint"` solves the IK of every task)."""
        if cost == "euclidean":
            return self.euclidean()
        from rapid.sequencing.joint import task_configurations

        q = task_configurations(self.T_world_tasks, self.q_depot, spec=spec)
        return joint_matrix(np.vstack([self.q_depot[None, :], q]))


def top_cover_fasteners(spec: CellSpec) -> np.ndarray:
    """TCP poses `T_world_tcp` `(68, 4, 4)` on the Ioniq 5 top cover's fasteners (step `s02`)."""
    from rapid.plan.templates import ioniq5

    step = next(s for s in ioniq5(spec).steps if s.id == TOP_COVER_STEP)
    return part_tcp_poses(step.parts, spec)


def tsp_instance(n: int, seed: int, spec: CellSpec | None = None) -> TspInstance:
    """The benchmark instance of `n` tasks (see the module docstring); `seed` picks subsets/points."""
    from rapid.kinematics.fk import fk_tcp

    spec = spec or CellSpec.default()
    if n < 1:
        raise ValidationError(f"must be >= 1, got {n}", path="n")
    q_home = spec.q_home()
    p_depot = fk_tcp(spec, q_home)[:3, 3]
    fasteners = top_cover_fasteners(spec)
    if len(fasteners) != N_TOP_COVER:  # pragma: no cover - the template changed
        raise RuntimeError(f"template step {TOP_COVER_STEP} has {len(fasteners)} fasteners, not 68")
    rng = np.random.default_rng(seed)
    if n == N_TOP_COVER:
        return TspInstance(fasteners, q_home, p_depot, "ioniq5 top-cover fasteners")
    if n < N_TOP_COVER:
        idx = np.sort(rng.choice(N_TOP_COVER, size=n, replace=False))
        source = f"{n} of the top-cover fasteners (seed {seed})"
        return TspInstance(fasteners[idx], q_home, p_depot, source)
    length, width, _ = spec.battery.size_m
    T_wb = spec.T_world_battery()
    z_battery = float(np.median(fasteners[:, 2, 3])) - T_wb[2, 3]
    xy = rng.uniform([-length / 2, -width / 2], [length / 2, width / 2], size=(n, 2))
    T = np.tile(T_wb @ rot_x(np.pi), (n, 1, 1))  # TCP z down, against the cover's normal
    T[:, :3, 3] = np.column_stack([xy, np.full(n, z_battery)]) @ T_wb[:3, :3].T + T_wb[:3, 3]
    return TspInstance(T, q_home, p_depot, f"{n} uniform points over the cover (seed {seed})")


def _timed(fn: Callable[[], list[int]]) -> tuple[list[int], float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def run_tsp_bench(
    n: int = N_TOP_COVER,
    seed: int = 0,
    *,
    cost: str = "euclidean",
    repeats: int = 5,
    ortools_limits_s: Sequence[float] = (0.2, 1.0),
    best_s: float = 10.0,
    best_lkh_runs: int = 50,
    certify_s: float = 60.0,
    closed: bool = False,
    spec: CellSpec | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[TspInstance, list[dict]]:
    """Run the benchmark; rows `{solver, tour_m, gap_to_best, solve_s, default, ...}`."""
    if repeats < 1:
        raise ValidationError(f"must be >= 1, got {repeats}", path="repeats")
    if cost not in COSTS:
        raise ValidationError(f"unknown cost {cost!r}; choose one of {COSTS}", path="cost")
    spec = spec or CellSpec.default()
    inst = tsp_instance(n, seed, spec)
    W = inst.matrix(cost, spec)
    E = W if cost == "euclidean" else inst.euclidean()
    say = progress or (lambda _msg: None)

    def measure(name: str, fns: list[Callable[[], list[int]]], **extra) -> dict:
        tours, lengths, times, orders = [], [], [], []
        for fn in fns:
            order, dt = _timed(fn)
            tours.append(route_cost(W, order, closed))
            lengths.append(route_cost(E, order, closed))
            times.append(dt)
            orders.append(order)
        say(f"{name} {extra or ''}: {statistics.median(tours):.4f}")
        return {
            "solver": name,
            "cost": cost,
            "tour_cost": statistics.median(tours),
            "tour_m": statistics.median(lengths),
            "tour_min": min(tours),
            "tour_max": max(tours),
            "solve_s": statistics.median(times),
            "repeats": len(fns),
            **extra,
            "_shortest": orders[int(np.argmin(tours))],
        }

    lkh_seeds = range(seed + 1, seed + 1 + repeats)
    rows = [
        measure(
            "lkh",
            [(lambda s=s: solve_lkh(W, closed, seed=s)) for s in lkh_seeds],
            time_limit_s=None,
        )
    ]
    for limit in ortools_limits_s:
        rows.append(
            measure(
                "ortools",
                [lambda lim=limit: solve_ortools(W, closed, time_limit_s=lim)] * repeats,
                time_limit_s=limit,
            )
        )
    rows.append(measure("nearest", [lambda: nearest_neighbour(W)] * repeats, time_limit_s=None))
    if cost != "euclidean":  # the order the Euclidean default gives, judged by this cost
        rows.append(
            measure(
                "lkh_euclidean",
                [(lambda s=s: solve_lkh(E, closed, seed=s)) for s in lkh_seeds],
                time_limit_s=None,
            )
        )

    long_ortools = measure(
        "best_known", [lambda: solve_ortools(W, closed, time_limit_s=best_s)], time_limit_s=best_s
    )
    long_lkh = measure(
        "best_known",
        [lambda: solve_lkh(W, closed, runs=best_lkh_runs, seed=seed + 1)],
        time_limit_s=None,
    )
    best = min((long_lkh, long_ortools), key=lambda r: r["tour_cost"])
    best["source"] = (
        f"min of lkh {best_lkh_runs} runs ({long_lkh['tour_cost']:.6f}) and "
        f"ortools {best_s:g} s ({long_ortools['tour_cost']:.6f})"
    )
    shortest_seen = min(rows, key=lambda r: r["tour_min"])
    if shortest_seen["tour_min"] < best["tour_cost"] - 1e-12:
        order = shortest_seen["_shortest"]
        best.update(tour_cost=shortest_seen["tour_min"], tour_m=route_cost(E, order, closed))
        best["source"] += "; a repeat found a shorter one"
    best["proven_optimal"] = False
    if certify_s > 0:
        say("certifying with the integer program")
        t0 = time.perf_counter()
        exact = optimal_route_milp(W, closed, time_limit_s=certify_s)
        if exact is None:
            best["source"] += f"; not certified within {certify_s:g} s"
        else:
            order, opt = exact
            best["source"] += (
                f"; integer-program optimum {opt:.6f} in {time.perf_counter() - t0:.2f} s"
            )
            if opt < best["tour_cost"] - 1e-9:
                best.update(tour_cost=opt, tour_m=route_cost(E, order, closed))
            best["proven_optimal"] = best["tour_cost"] <= opt + 1e-9
    best["tour_min"] = best["tour_max"] = best["tour_cost"]
    rows.append(best)

    for r in rows:
        r["gap_to_best"] = r["tour_cost"] / best["tour_cost"] - 1.0
        r["gap_worst"] = r["tour_max"] / best["tour_cost"] - 1.0
        r["default"] = r["solver"] == DEFAULT_SOLVER
        del r["_shortest"]
    return inst, rows
