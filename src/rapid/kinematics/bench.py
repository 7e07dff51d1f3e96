"""`rapid bench ik`: the research's IK table on our chain, baseline and peers measured in the same run.

Goal poses are reachable by construction: for each, a TCP target over the battery cover (0 to
`height_max_m` above it, socket down within a `tilt_deg` cone, random turn about the socket axis)
and a gantry position uniform over the travel are drawn; the closed form at that one gantry position
gives the configurations that pass the filters, one is drawn at random, and the goal is its FK. So
every goal is the TCP pose of a valid configuration (rejection sampling until one exists), while
the solvers under test start from `CellSpec.q_home()` and know nothing of it.

Methods (rows): `kdl_1_seed` and `kdl_50_seeds` (KDL's NR_JL: the Orocos C++ library when `PyKDL`
imports, else our Python re-implementation, see `kdl_baseline`; success = converged and passes the
same filters, which are checked outside the clock), with the C++ library also `kdl_python_1_seed`
(the re-implementation on the same goals, and how often it agrees with the library),
`analytical` (`GantryIK.solve`, one call per pose, timed per pose; `analytical_numpy` the same with
the numpy backend when the compiled one is in use),
`analytical_batch` (`GantryIK.solve_batch` over `batch_poses` poses: throughput), and with peers
`eaik_6dof`, `ur_analytic_ik_6dof`, `analytical_6dof` (bare 6-DoF solve of each goal's
`T_base_tool0` at its own gantry position, calls interleaved per pose so load noise hits all
alike, and every peer solution cross-checked against ours). Rows that return a configuration
also give the median IK cost (the paper's, from `q_current`) and manipulability of the one returned,
so the quality of a solution stands beside its price.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import ConfigError
from rapid.kinematics.fk import fk_tcp
from rapid.kinematics.gantry import GantryIK
from rapid.kinematics.kdl_baseline import KdlNrJlSolver, OrocosKdlSolver, make_kdl_solver
from rapid.kinematics.ur_ik import URAnalyticIK

__all__ = [
    "GoalSet",
    "sample_goal_poses",
    "run_ik_bench",
    "PAPER_ROWS",
    "DEFAULT_TILT_DEG",
    "DEFAULT_HEIGHT_MAX_M",
]

DEFAULT_TILT_DEG = 20.0
DEFAULT_HEIGHT_MAX_M = 0.15
DEFAULT_MARGIN_M = 0.05
PAPER_ROWS = {
    "kdl_1_seed": {"candidates": "1", "success_pct": 25.7, "mean_s": 1.47},
    "kdl_50_seeds": {"candidates": "<= 50", "success_pct": 73.0, "mean_s": 10.46},
    "analytical": {"candidates": "<= 168", "success_pct": 99.3, "mean_s": 0.31},
}
"""The research system's Table (FIGURES.md): not ours, printed beside ours."""


@dataclass(frozen=True)
class GoalSet:
    """Goal poses and the configurations they were made from.

    Attributes:
        T_world_tcp: `(n, 4, 4)` goals.
        q_source: `(n, 7)` the valid configurations whose FK they are.
        draws: candidate targets drawn in total (acceptance = n / draws).
    """

    T_world_tcp: np.ndarray
    q_source: np.ndarray
    draws: int


def _random_targets(spec: CellSpec, n: int, rng: np.random.Generator, tilt_deg: float,
                    height_max_m: float, margin_m: float) -> np.ndarray:  # fmt: skip
    L, W, H = spec.battery.size_m
    hx, hy = L / 2 - margin_m, W / 2 - margin_m
    p_batt = np.stack(
        [rng.uniform(-hx, hx, n), rng.uniform(-hy, hy, n), H + rng.uniform(0, height_max_m, n)], 1
    )
    T_wb = spec.T_world_battery()
    p = p_batt @ T_wb[:3, :3].T + T_wb[:3, 3]
    # approach (tcp z) within a cone about world -z, uniform on the spherical cap
    cos_t = rng.uniform(math.cos(math.radians(tilt_deg)), 1.0, n)
    sin_t = np.sqrt(1 - cos_t**2)
    az = rng.uniform(-math.pi, math.pi, n)
    z = np.stack([sin_t * np.cos(az), sin_t * np.sin(az), -cos_t], 1)
    # any x perpendicular to z, then a uniform turn about z
    ref = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    yaw = rng.uniform(-math.pi, math.pi, n)[:, None]
    x, y = np.cos(yaw) * x + np.sin(yaw) * y, -np.sin(yaw) * x + np.cos(yaw) * y
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, p
    T[:, 3, 3] = 1.0
    return T


def sample_goal_poses(
    spec: CellSpec,
    n: int,
    rng: np.random.Generator,
    tilt_deg: float = DEFAULT_TILT_DEG,
    height_max_m: float = DEFAULT_HEIGHT_MAX_M,
    margin_m: float = DEFAULT_MARGIN_M,
) -> GoalSet:
    """`n` goal poses reachable by construction (see the module docstring)."""
    if n < 1:
        raise ConfigError(f"--poses must be >= 1, got {n}")
    one = GantryIK(spec, gantry_offsets_m=(0.0,))
    arm_home = spec.q_home()[1:]
    qs = []
    draws = 0
    have = 0
    while have < n:
        m = max(64, 2 * (n - have))
        T = _random_targets(spec, m, rng, tilt_deg, height_max_m, margin_m)
        q0 = rng.uniform(0.0, spec.gantry.travel_m, m)
        draws += m
        res = one.solve_batch(T, np.concatenate([q0[:, None], np.tile(arm_home, (m, 1))], 1))
        for i in np.flatnonzero(res.found):
            k = int(rng.integers(res.n_valid[i]))
            qs.append(res.q[i, k])
            have += 1
            if have == n:
                break
    q = np.array(qs)
    return GoalSet(T_world_tcp=fk_tcp(spec, q), q_source=q, draws=draws)


def _stats(times_s: list[float] | np.ndarray) -> dict[str, float]:
    t = np.asarray(times_s, dtype=float)
    return {
        "mean_s": float(t.mean()),
        "median_s": float(np.median(t)),
        "p95_s": float(np.percentile(t, 95)),
    }


def _progress(enabled: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not enabled,
        transient=True,
    )


def _same_set(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether two solution sets `(n, 6)` are equal as sets, angles modulo 2 pi."""
    if len(a) != len(b):
        return False
    if len(a) == 0:
        return True
    d = np.abs((a[:, None, :] - b[None, :, :] + math.pi) % (2 * math.pi) - math.pi).max(axis=2)
    return bool(np.all(d.min(axis=1) < tol) and np.all(d.min(axis=0) < tol))


def run_ik_bench(
    spec: CellSpec,
    poses: int = 1000,
    seed: int = 0,
    kdl_poses: int | None = None,
    kdl_seeds: int = 50,
    kdl_best: bool = True,
    kdl_backend: str = "auto",
    batch_poses: int = 10_000,
    peers: bool = False,
    tilt_deg: float = DEFAULT_TILT_DEG,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the benchmark; returns `{"config": {...}, "rows": [...], "checks": {...}}`.

    `kdl_poses` (default: all) limits the KDL rows to the first poses (they cost seconds each).
    `kdl_best` adds `kdl_<seeds>_seeds_best`: every seed solved and the lowest-cost valid answer
    kept (the same question the analytical solver answers), beside the first-success restarts.
    `kdl_backend` is `auto` (Orocos KDL when installed), `orocos` or `python`.
    """
    kdl_poses = poses if kdl_poses is None else min(kdl_poses, poses)
    if kdl_poses < 0 or batch_poses < 0:
        raise ConfigError("--kdl-poses and --batch-poses must be >= 0")
    say = log or (lambda s: None)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    goals = sample_goal_poses(spec, poses, rng, tilt_deg=tilt_deg)
    say(
        f"seed {seed}: {poses} goal poses over the cover (tilt <= {tilt_deg:g} deg), "
        f"{goals.draws} targets drawn, {time.perf_counter() - t0:.1f} s"
    )
    q_home = spec.q_home()
    ik = GantryIK(spec)
    kdl_name = None
    rows: list[dict] = []
    checks: dict = {}
    T_all = goals.T_world_tcp

    with _progress(progress) as bar:
        # --- analytical, one call per pose (the numpy backend too when the compiled one runs)
        backends = [ik.backend] + (["numpy"] if ik.backend != "numpy" else [])
        for backend in backends:
            name = "analytical" if backend == ik.backend else f"analytical_{backend}"
            solver = ik if backend == ik.backend else GantryIK(spec, backend=backend)
            rows.append(_analytical_row(name, solver, T_all, q_home, bar, checks))
            say(
                f"{name} ({backend}): {rows[-1]['success_rate']:.2%} in {rows[-1]['total_s']:.2f} s"
            )

        # --- analytical, batched throughput
        if batch_poses:
            reps = -(-batch_poses // poses)
            Tb = np.tile(T_all, (reps, 1, 1))[:batch_poses]
            chunk = 500
            ik.solve_batch(Tb[:chunk], q_home)  # warm-up
            t = time.perf_counter()
            found = 0
            for s in range(0, batch_poses, chunk):
                found += int(ik.solve_batch(Tb[s : s + chunk], q_home).found.sum())
            dt = time.perf_counter() - t
            rows.append(
                {
                    "method": "analytical_batch",
                    "poses": batch_poses,
                    "success_rate": found / batch_poses,
                    "mean_s": dt / batch_poses,
                    "median_s": None,
                    "p95_s": None,
                    "poses_per_s": batch_poses / dt,
                    "chunk": chunk,
                }
            )
            say(f"analytical_batch: {batch_poses / dt:,.0f} poses/s")

        # --- the KDL baselines
        if kdl_poses:
            kdl = make_kdl_solver(spec, kdl_backend)
            kdl_name = "orocos" if isinstance(kdl, OrocosKdlSolver) else "python"
            say(f"KDL baseline: {kdl_name} ({type(kdl).__name__})")

            def score(q: np.ndarray) -> float | None:  # the analytical solver's filters and cost
                ev = ik.evaluate(q, q_home)
                return float(ev["cost"]) if bool(ev["valid"]) else None

            methods = [
                ("kdl_1_seed", kdl, 1, False),
                (f"kdl_{kdl_seeds}_seeds", kdl, kdl_seeds, False),
            ]
            if kdl_best:
                methods.append((f"kdl_{kdl_seeds}_seeds_best", kdl, kdl_seeds, True))
            if kdl_name == "orocos":
                methods.append(("kdl_python_1_seed", KdlNrJlSolver(spec), 1, False))
            final_q: dict[str, list] = {}
            for method, solver, n_seeds, best_of in methods:
                # every method draws the same seed sequence
                kdl_rng = np.random.default_rng([seed, 1])
                times, ok, conv, att, cost, mu = [], [], [], [], [], []
                final_q[method] = []
                task = bar.add_task(method, total=kdl_poses)
                for i in range(kdl_poses):
                    if best_of:
                        res = solver.solve_best(T_all[i], q_home, n_seeds, kdl_rng, score)
                    else:
                        res = solver.solve_restarts(
                            T_all[i], q_home, seeds=n_seeds, rng=kdl_rng, accept=ik.is_valid
                        )
                    final_q[method].append((res.converged, res.q))
                    times.append(res.time_s)
                    ok.append(res.success)
                    conv.append(res.converged)
                    att.append(res.attempts)
                    if res.success:  # the same cost and manipulability, outside the timing
                        ev = ik.evaluate(res.q, q_home)
                        cost.append(float(ev["cost"]))
                        mu.append(float(ev["manipulability"]))
                    bar.advance(task)
                bar.remove_task(task)
                rows.append(
                    {
                        "method": method,
                        "backend": "python" if isinstance(solver, KdlNrJlSolver) else "orocos",
                        "poses": kdl_poses,
                        "success_rate": float(np.mean(ok)),
                        **_stats(times),
                        "candidates_mean": float(np.mean(att)),
                        "converged_rate": float(np.mean(conv)),
                        "manipulability_median": float(np.median(mu)) if mu else None,
                        "cost_median": float(np.median(cost)) if cost else None,
                    }
                )
                say(f"{method}: {rows[-1]['success_rate']:.2%} in {sum(times):.1f} s")
            if "kdl_python_1_seed" in final_q:
                checks["kdl_python_vs_orocos"] = _kdl_agreement(
                    final_q["kdl_1_seed"], final_q["kdl_python_1_seed"]
                )

        # --- bare 6-DoF cores against the peers
        if peers:
            rows += _peer_rows(spec, goals, bar, checks)

    by = {r["method"]: r for r in rows}
    kdl_many = f"kdl_{kdl_seeds}_seeds"
    if "analytical" in by and "analytical_numpy" in by:
        checks["compiled_vs_numpy_median"] = (
            by["analytical_numpy"]["median_s"] / by["analytical"]["median_s"]
        )
    if kdl_many in by and "analytical" in by:
        checks["speedup_vs_kdl_many_mean"] = by[kdl_many]["mean_s"] / by["analytical"]["mean_s"]
        checks["speedup_vs_kdl_many_median"] = (
            by[kdl_many]["median_s"] / by["analytical"]["median_s"]
        )
    if f"{kdl_many}_best" in by and "analytical" in by:
        best = by[f"{kdl_many}_best"]
        checks["speedup_vs_kdl_many_best_mean"] = best["mean_s"] / by["analytical"]["mean_s"]
        checks["speedup_vs_kdl_many_best_median"] = best["median_s"] / by["analytical"]["median_s"]
    peer_medians = [by[m]["median_s"] for m in ("eaik_6dof", "ur_analytic_ik_6dof") if m in by]
    if peer_medians and "analytical_6dof" in by:
        checks["core_vs_fastest_peer_median"] = by["analytical_6dof"]["median_s"] / min(
            peer_medians
        )
    return {
        "config": {
            "poses": poses,
            "seed": seed,
            "kdl_poses": kdl_poses,
            "kdl_seeds": kdl_seeds,
            "kdl_best": kdl_best,
            "kdl_backend": kdl_name if kdl_poses else None,
            "analytical_backend": ik.backend,
            "batch_poses": batch_poses,
            "tilt_deg": tilt_deg,
            "height_max_m": DEFAULT_HEIGHT_MAX_M,
            "q_current": q_home.tolist(),
            "goal_draws": goals.draws,
        },
        "rows": rows,
        "checks": checks,
    }


def _analytical_row(
    name: str, ik: GantryIK, T_all: np.ndarray, q_home: np.ndarray, bar, checks: dict
) -> dict:
    """`GantryIK.solve` once per pose from `q_home`, each call timed on its own."""
    spec = ik.spec
    poses = len(T_all)
    ik.solve(T_all[0], q_home)  # warm-up (and the compiled backend's first-call compile)
    times, ok, cands, mu, cost, err = [], [], [], [], [], 0.0
    task = bar.add_task(name, total=poses)
    for i in range(poses):
        t = time.perf_counter()
        r = ik.solve(T_all[i], q_home)
        times.append(time.perf_counter() - t)
        ok.append(len(r) > 0)
        cands.append(r.candidates)
        if len(r):
            mu.append(float(r.manipulability[0]))
            cost.append(float(r.cost[0]))
            err = max(err, float(np.abs(fk_tcp(spec, r.best) - T_all[i]).max()))
        bar.advance(task)
    bar.remove_task(task)
    checks[f"{name}_max_fk_error"] = err
    return {
        "method": name,
        "backend": ik.backend,
        "poses": poses,
        "success_rate": float(np.mean(ok)),
        **_stats(times),
        "total_s": float(np.sum(times)),
        "candidates_mean": float(np.mean(cands)),
        "manipulability_median": float(np.median(mu)) if mu else None,
        "cost_median": float(np.median(cost)) if cost else None,
    }


def _kdl_agreement(lib: list, ours: list, tol: float = 1e-5) -> dict:
    """How often the Python re-implementation matches the C++ library from the same seed."""
    both = [
        np.abs(a[1] - b[1]).max() < tol for a, b in zip(lib, ours, strict=True) if a[0] and b[0]
    ]
    return {
        "poses": len(lib),
        "converged_orocos": sum(a[0] for a in lib),
        "converged_python": sum(b[0] for b in ours),
        "same_q_rate_when_both_converged": float(np.mean(both)) if both else None,
    }


def _peer_rows(spec: CellSpec, goals: GoalSet, bar, checks: dict) -> list[dict]:
    from rapid.errors import RapidError

    try:
        import eaik.IK_DH as eaik_dh
        import ur_analytic_ik
    except ImportError as exc:
        raise RapidError(
            f"--peers needs the 'peers' extra (pip install -e '.[peers]'): {exc}"
        ) from None
    if spec.arm.model != "UR16e":
        raise RapidError(f"--peers compares against the UR16e; this cell's arm is {spec.arm.model}")
    dh = spec.arm.dh_array()
    robot = eaik_dh.DhRobot(dh[:, 2], dh[:, 1], dh[:, 0])
    ur = ur_analytic_ik.ur16e.inverse_kinematics
    ours = URAnalyticIK(spec.arm)
    # each goal's flange pose in the UR base frame at the gantry position it was made at
    T_wb = spec.T_world_gantry(goals.q_source[:, 0]) @ spec.T_gantry_urbase()
    T_tcp_tool0 = np.linalg.inv(spec.T_tool0_tcp())
    T_b = np.linalg.inv(T_wb) @ goals.T_world_tcp @ T_tcp_tool0
    T_b = np.ascontiguousarray(T_b)
    n = len(T_b)
    calls = {
        "eaik_6dof": lambda T: robot.IK(T).Q,
        "ur_analytic_ik_6dof": ur,
        "analytical_6dof": ours.solve,
    }
    scalar = None
    if ours.backend != "numpy":  # the pure-Python scalar path beside the compiled one
        scalar = URAnalyticIK(spec.arm, backend="numpy")
        calls["analytical_6dof_python"] = scalar.solve
    names = list(calls)
    per = {m: np.empty(n) for m in names}
    reps = 20
    agree = {"eaik_6dof": 0, "ur_analytic_ik_6dof": 0}
    solved = dict.fromkeys(names, 0)
    agree_python = 0
    for m in names:  # warm-up
        calls[m](T_b[0])
    task = bar.add_task("6-DoF cores", total=n)
    timer = time.perf_counter
    for i in range(n):
        T = T_b[i]
        for j in range(len(names)):  # rotate the order pose by pose
            m = names[(i + j) % len(names)]
            f = calls[m]
            t = timer()
            for _ in range(reps):
                f(T)
            per[m][i] = (timer() - t) / reps
        mine = ours.solve(T)
        sol = robot.IK(T)
        theirs = np.asarray(sol.Q)[~np.asarray(sol.is_LS, dtype=bool)]
        theirs_ur = np.asarray(ur(T)).reshape(-1, 6)
        if scalar is not None:
            mine_python = scalar.solve(T)
            agree_python += _same_set(mine, mine_python, tol=1e-12)
            solved["analytical_6dof_python"] += len(mine_python) > 0
        agree["eaik_6dof"] += _same_set(mine, theirs)
        agree["ur_analytic_ik_6dof"] += _same_set(mine, theirs_ur)
        cores = ("eaik_6dof", "ur_analytic_ik_6dof", "analytical_6dof")
        for m, s in zip(cores, (theirs, theirs_ur, mine), strict=True):
            solved[m] += len(s) > 0
        bar.advance(task)
    bar.remove_task(task)
    ours_backend = "python" if ours.backend == "numpy" else ours.backend  # the scalar path
    backend_of = {"eaik_6dof": "c++", "ur_analytic_ik_6dof": "c++", "analytical_6dof": ours_backend,
                  "analytical_6dof_python": "python"}  # fmt: skip
    rows = []
    for m in names:
        row = {
            "method": m,
            "backend": backend_of[m],
            "poses": n,
            "success_rate": solved[m] / n,
            **_stats(per[m]),
            "reps": reps,
        }
        if m in agree:
            row["same_solutions_rate"] = agree[m] / n
        rows.append(row)
    checks["peer_agreement"] = {m: agree[m] / n for m in agree}
    if scalar is not None:
        checks["core_compiled_vs_python_same_rate"] = agree_python / n
    return rows
