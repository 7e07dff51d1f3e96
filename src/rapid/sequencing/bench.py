"""`rapid bench tsp`: tour length and solve time of the task-ordering solvers on one instance.

Instance (`tsp_instance`): `n = 68` is the Ioniq 5 top cover's fasteners (step `s02` of
`rapid.plan.templates.ioniq5()`), placed in `world` by the cell's battery placement; `n < 68` a
seeded random subset of them; `n > 68` seeded uniform random points over the cover's top face. The
depot is the TCP at the home configuration `spec.q_home()`. Routes are open paths from the depot
(the `rapid.sequencing` default) unless `closed`.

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
from rapid.sequencing.certify import optimal_route_milp
from rapid.sequencing.costs import euclidean_matrix, route_cost
from rapid.sequencing.lkh import solve_lkh
from rapid.sequencing.nearest import nearest_neighbour
from rapid.sequencing.order import DEFAULT_SOLVER
from rapid.sequencing.ortools_solver import solve_ortools
from rapid.sequencing.parts import part_tcp_poses

__all__ = ["TspInstance", "top_cover_fasteners", "tsp_instance", "run_tsp_bench"]

N_TOP_COVER = 68
TOP_COVER_STEP = "s02"  # the cover fasteners of `rapid.plan.templates.ioniq5()`


@dataclass(frozen=True)
class TspInstance:
    """Task TCP positions `p_world_tasks` (n, 3) and the depot `p_world_depot` (3,) [m]."""

    p_world_tasks: np.ndarray
    p_world_depot: np.ndarray
    source: str

    def matrix(self) -> np.ndarray:
        return euclidean_matrix(np.vstack([self.p_world_depot[None, :], self.p_world_tasks]))


def top_cover_fasteners(spec: CellSpec) -> np.ndarray:
    """TCP positions `(68, 3)` in `world` [m] of the Ioniq 5 top cover's fasteners (step `s02`)."""
    from rapid.plan.templates import ioniq5

    step = next(s for s in ioniq5(spec).steps if s.id == TOP_COVER_STEP)
    return part_tcp_poses(step.parts, spec)[:, :3, 3]


def tsp_instance(n: int, seed: int, spec: CellSpec | None = None) -> TspInstance:
    """The benchmark instance of `n` tasks (see the module docstring); `seed` picks subsets/points."""
    from rapid.kinematics.fk import fk_tcp

    spec = spec or CellSpec.default()
    if n < 1:
        raise ValidationError(f"must be >= 1, got {n}", path="n")
    p_depot = fk_tcp(spec, spec.q_home())[:3, 3]
    fasteners = top_cover_fasteners(spec)
    if len(fasteners) != N_TOP_COVER:  # pragma: no cover - the template changed
        raise RuntimeError(f"template step {TOP_COVER_STEP} has {len(fasteners)} fasteners, not 68")
    rng = np.random.default_rng(seed)
    if n == len(fasteners):
        return TspInstance(fasteners, p_depot, "ioniq5 top-cover fasteners")
    if n < len(fasteners):
        idx = np.sort(rng.choice(len(fasteners), size=n, replace=False))
        return TspInstance(fasteners[idx], p_depot, f"{n} of the top-cover fasteners (seed {seed})")
    length, width, _ = spec.battery.size_m
    z_top = float(np.median(fasteners[:, 2]))
    T = spec.T_world_battery()
    xy = rng.uniform([-length / 2, -width / 2], [length / 2, width / 2], size=(n, 2))
    p_battery = np.column_stack([xy, np.full(n, z_top - T[2, 3])])
    p_world = p_battery @ T[:3, :3].T + T[:3, 3]
    return TspInstance(p_world, p_depot, f"{n} uniform points over the cover (seed {seed})")


def _timed(fn: Callable[[], list[int]]) -> tuple[list[int], float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def run_tsp_bench(
    n: int = N_TOP_COVER,
    seed: int = 0,
    *,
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
    inst = tsp_instance(n, seed, spec)
    W = inst.matrix()
    say = progress or (lambda _msg: None)

    def measure(name: str, fns: list[Callable[[], list[int]]], **extra) -> dict:
        tours, times = [], []
        for fn in fns:
            order, dt = _timed(fn)
            tours.append(route_cost(W, order, closed))
            times.append(dt)
        say(f"{name} {extra or ''}: {statistics.median(tours):.4f} m")
        return {
            "solver": name,
            "tour_m": statistics.median(tours),
            "tour_min_m": min(tours),
            "tour_max_m": max(tours),
            "solve_s": statistics.median(times),
            "repeats": len(fns),
            **extra,
        }

    rows = [
        measure(
            "lkh",
            [
                (lambda s=s: solve_lkh(W, closed, seed=s))
                for s in range(seed + 1, seed + 1 + repeats)
            ],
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

    long_ortools = measure(
        "best_known", [lambda: solve_ortools(W, closed, time_limit_s=best_s)], time_limit_s=best_s
    )
    long_lkh = measure(
        "best_known",
        [lambda: solve_lkh(W, closed, runs=best_lkh_runs, seed=seed + 1)],
        time_limit_s=None,
    )
    best = min((long_lkh, long_ortools), key=lambda r: r["tour_m"])
    best["source"] = (
        f"min of lkh {best_lkh_runs} runs ({long_lkh['tour_m']:.6f} m) and "
        f"ortools {best_s:g} s ({long_ortools['tour_m']:.6f} m)"
    )
    seen = min(r["tour_min_m"] for r in rows)
    if seen < best["tour_m"] - 1e-12:
        best = {**best, "tour_m": seen, "source": best["source"] + "; a repeat found shorter"}
    best["proven_optimal"] = False
    if certify_s > 0:
        say("certifying with the integer program")
        t0 = time.perf_counter()
        exact = optimal_route_milp(W, closed, time_limit_s=certify_s)
        if exact is None:
            best["source"] += f"; not certified within {certify_s:g} s"
        else:
            opt = exact[1]
            best["source"] += (
                f"; integer-program optimum {opt:.6f} m in {time.perf_counter() - t0:.2f} s"
            )
            if opt < best["tour_m"] - 1e-9:
                best.update(tour_m=opt, tour_min_m=opt, tour_max_m=opt)
            best["proven_optimal"] = best["tour_m"] <= opt + 1e-9
    rows.append(best)

    for r in rows:
        r["gap_to_best"] = r["tour_m"] / best["tour_m"] - 1.0
        r["gap_worst"] = r["tour_max_m"] / best["tour_m"] - 1.0
        r["default"] = r["solver"] == DEFAULT_SOLVER
    return inst, rows
