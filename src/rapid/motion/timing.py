"""Time parameterisation of joint-space paths under the cell's speed and acceleration limits.

`time_parameterize(spec, path) -> Trajectory` gives every plan a duration in seconds that respects
`spec.qd_max` and `spec.qdd_max` (gantry included, after the safety scales):

- `method="toppra"` (default for paths of more than two vertices): TOPP-RA's time-optimal
  parameterisation of a cubic spline through the path (segments longer than `max_knot_step` are
  densified first, so the spline stays close to the polyline). TOPP-RA enforces its constraints at
  grid points only; between them the result can exceed the acceleration limit. Where it does by
  more than 5 % (a coarse grid over a path whose curvature changes quickly), TOPP-RA is run again
  on a grid through every knot and the faster result kept. The output is then sampled densely (2 x the output rate), the worst ratios to the limits measured, and
  the whole trajectory slowed uniformly in time by `k = max(1, v_ratio, sqrt(a_ratio))` (time
  scaling by k divides speeds by k and accelerations by k^2), then checked again. A TOPP-RA failure
  falls back to the trapezoid method.
- `method="trapezoid"`: rest-to-rest along each straight segment with a synchronised trapezoidal
  (or triangular) profile; exact, follows the polyline exactly, slower through corners.

Samples are clipped to the joint limits (a spline through a path that touches a limit overshoots
it by a hair; clipping never increases a finite difference). The result is sampled at a uniform
`dt_s` (the last sample at the duration; the trapezoid method
adds the vertex times, so its samples' polyline is the path itself), with velocities and
accelerations evaluated from the continuous trajectory. Finite differences of the samples are
bounded by the continuous maxima (mean-value theorem), so a device that interpolates the samples
stays within the limits too.
Units: s, m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError

__all__ = ["Trajectory", "time_parameterize", "rest_to_rest", "limit_ratios", "DEFAULT_DT_S"]

DEFAULT_DT_S = 0.01
"""Output sample period [s]."""
_LIMIT_SLACK = 1.0 - 1e-6  # aim just under the limits so rounding never crosses them


@dataclass(frozen=True)
class Trajectory:
    """A time-parameterised joint path: samples `t_s` (N,) from 0 [s], `q`, `qd`, `qdd` (N, 7)
    [m, rad; per s; per s^2], `method` used."""

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    method: str

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def __len__(self) -> int:
        return len(self.t_s)

    def at(self, t_s: float | np.ndarray) -> np.ndarray:
        """Configuration(s) at time(s) `t_s` by linear interpolation of the samples."""
        t = np.clip(np.asarray(t_s, dtype=float), self.t_s[0], self.t_s[-1])
        return np.stack([np.interp(t, self.t_s, self.q[:, j]) for j in range(7)], axis=-1)

    def joint_trajectory(self):
        """The `rapid.devices.interfaces.JointTrajectory` the arm executes."""
        from rapid.devices.interfaces import JointTrajectory

        return JointTrajectory(t_s=self.t_s, q=self.q)


def limit_ratios(spec: CellSpec, traj: Trajectory) -> dict[str, float]:
    """Worst ratio to the limits per quantity: `qd`, `qdd` (stored samples) and `qd_fd`, `qdd_fd`
    (finite differences of the samples). <= 1 everywhere means within the limits."""
    vmax, amax = spec.qd_max, spec.qdd_max
    out = {
        "qd": float(np.max(np.abs(traj.qd) / vmax)) if len(traj) else 0.0,
        "qdd": float(np.max(np.abs(traj.qdd) / amax)) if len(traj) else 0.0,
        "qd_fd": 0.0,
        "qdd_fd": 0.0,
    }
    if len(traj) >= 2:
        dt = np.diff(traj.t_s)
        v = np.diff(traj.q, axis=0) / dt[:, None]
        out["qd_fd"] = float(np.max(np.abs(v) / vmax))
        if len(traj) >= 3:
            a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
            out["qdd_fd"] = float(np.max(np.abs(a) / amax))
    return out


# ---- continuous profiles ---------------------------------------------------------------------
class _Segments:
    """Rest-to-rest trapezoidal profiles along each segment of a polyline."""

    def __init__(self, path: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> None:
        self.a = path[:-1]
        self.d = np.diff(path, axis=0)
        absd = np.abs(self.d)
        with np.errstate(divide="ignore"):
            sd = np.min(np.where(absd > 0, vmax / absd, np.inf), axis=1) * _LIMIT_SLACK
            sdd = np.min(np.where(absd > 0, amax / absd, np.inf), axis=1) * _LIMIT_SLACK
        moving = np.isfinite(sd)
        self.sd, self.sdd = np.where(moving, sd, 1.0), np.where(moving, sdd, 1.0)
        tri = self.sd**2 / self.sdd >= 1.0
        self.t_acc = np.where(tri, np.sqrt(1.0 / self.sdd), self.sd / self.sdd)
        self.v_peak = self.t_acc * self.sdd
        cruise = np.where(tri, 0.0, (1.0 - self.sd**2 / self.sdd) / np.where(tri, 1.0, self.sd))
        self.T = np.where(moving, 2.0 * self.t_acc + cruise, 0.0)
        self.t0 = np.concatenate([[0.0], np.cumsum(self.T)])
        self.duration = float(self.t0[-1])
        self.end = path[-1]

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(t, 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, len(self.T) - 1)
        tau = t - self.t0[i]
        T, ta, vp, acc = self.T[i], self.t_acc[i], self.v_peak[i], self.sdd[i]
        s = np.where(
            tau < ta,
            0.5 * acc * tau**2,
            np.where(
                tau <= T - ta, 0.5 * acc * ta**2 + vp * (tau - ta), 1.0 - 0.5 * acc * (T - tau) ** 2
            ),
        )
        sd = np.where(tau < ta, acc * tau, np.where(tau <= T - ta, vp, acc * (T - tau)))
        sdd = np.where(tau < ta, acc, np.where(tau <= T - ta, 0.0, -acc))
        s = np.where(T > 0, np.clip(s, 0.0, 1.0), 1.0)
        d = self.d[i]
        q = self.a[i] + s[:, None] * d
        return q, sd[:, None] * d, sdd[:, None] * d


def _densify(path: np.ndarray, max_step: float) -> np.ndarray:
    """Insert vertices so that no joint moves more than `max_step` between neighbours."""
    d = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.max(np.abs(d), axis=1) / max_step)).astype(int)
    if np.all(n == 1):
        return path
    seg = np.repeat(np.arange(len(d)), n)
    k = np.concatenate([np.arange(1, m + 1) / m for m in n])
    return np.vstack([path[:1], path[seg] + k[:, None] * d[seg]])


_CONSTRAINTS: dict[tuple, list] = {}


def _constraints(vmax: np.ndarray, amax: np.ndarray) -> list:
    """TOPP-RA's joint constraints, built once per limit set (their constructors are slow)."""
    key = (tuple(vmax), tuple(amax))
    if key not in _CONSTRAINTS:
        import toppra.constraint as constraint

        _CONSTRAINTS.clear()
        _CONSTRAINTS[key] = [
            constraint.JointVelocityConstraint(np.column_stack([-vmax, vmax])),
            constraint.JointAccelerationConstraint(np.column_stack([-amax, amax])),
        ]
    return _CONSTRAINTS[key]


class _ConstAccel:
    """Evaluation of a TOPP-RA parameterisation: constant path acceleration between grid points
    (as toppra's `ParametrizeConstAccel`, vectorised)."""

    def __init__(self, geom, ss: np.ndarray, sd: np.ndarray) -> None:
        self.geom, self.ss = geom, ss
        self.sd = np.maximum(sd, 0.0)
        ds = np.diff(ss)
        self.u = (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds)
        self.t = np.concatenate([[0.0], np.cumsum(2.0 * ds / (self.sd[:-1] + self.sd[1:]))])
        self.duration = float(self.t[-1])

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(t, 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        dt = t - self.t[i]
        u = self.u[i]
        v = self.sd[i] + dt * u
        s = np.clip(self.ss[i] + dt * self.sd[i] + 0.5 * dt * dt * u, self.ss[0], self.ss[-1])
        d1 = self.geom(s, 1)
        q = self.geom(s)
        qd = d1 * v[:, None]
        qdd = self.geom(s, 2) * (v * v)[:, None] + d1 * u[:, None]
        return q, qd, qdd


def _toppra(
    path: np.ndarray, vmax: np.ndarray, amax: np.ndarray, max_knot_step: float, fine: bool = False
):
    """TOPP-RA over a cubic spline through the (densified) path; None when it fails. The grid
    has about one point per two knots, or (`fine`) every knot and the midpoints between them."""
    import toppra as ta
    import toppra.algorithm as algo

    wp = _densify(path, max_knot_step)
    chord = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    wp = wp[np.concatenate([[True], chord > 1e-9])]
    if len(wp) < 2:
        return None
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    ss /= ss[-1]
    # not-a-knot, not clamped: clamped ends (zero path derivative) make TOPP-RA crawl there.
    geom = ta.SplineInterpolator(ss, wp, bc_type="not-a-knot")
    if fine:
        grid = np.union1d(ss, 0.5 * (ss[1:] + ss[:-1]))
        if len(grid) > 400:
            grid = np.union1d(grid[:: math.ceil(len(grid) / 400)], [1.0])
    else:
        grid = np.linspace(0.0, 1.0, int(np.clip(len(wp) // 2, 30, 80)))
    instance = algo.TOPPRA(_constraints(vmax, amax), geom, gridpoints=grid, solver_wrapper="seidel")
    try:
        _, sd, _ = instance.compute_parameterization(0.0, 0.0)
    except Exception:  # noqa: BLE001 - toppra raises assorted errors on infeasible grids
        return None
    if sd is None or not np.all(np.isfinite(sd)) or np.any(sd[1:-1] <= 0):
        return None
    fn = _ConstAccel(geom, grid, sd)
    if not (math.isfinite(fn.duration) and fn.duration > 0):
        return None
    return fn


def _excess(fn, vmax: np.ndarray, amax: np.ndarray, dt_s: float) -> float:
    """The time scaling a TOPP-RA result needs to meet the limits (>= 1), on a dt/2 grid."""
    _, _, qd, qdd = _sample(fn, fn.duration, 1.0, 0.5 * dt_s)
    v = float(np.max(np.abs(qd) / vmax))
    a = float(np.max(np.abs(qdd) / amax))
    return max(1.0, v, math.sqrt(a))


def _sample(fn, duration: float, k: float, dt_s: float):
    """Samples of a trajectory slowed by `k`: t' = k t. For rest-to-rest segments the vertex
    times are included, so the samples' polyline is the path itself."""
    n = max(2, math.ceil(k * duration / dt_s) + 1)
    t = np.linspace(0.0, k * duration, n)
    if isinstance(fn, _Segments) and len(fn.t0) > 2:
        t = np.union1d(t, k * fn.t0)
        t = t[np.concatenate([[True], np.diff(t) > 1e-6])]
    q, qd, qdd = fn(t / k)
    return t, q, qd / k, qdd / (k * k)


def rest_to_rest(spec: CellSpec, path: np.ndarray, dt_s: float = DEFAULT_DT_S) -> Trajectory:
    """`time_parameterize(method="trapezoid")` without its verification pass: the synchronised
    time-optimal trapezoid along each segment of a path inside the joint limits is within
    `spec.qd_max` / `spec.qdd_max` by construction (aimed just under them), its samples lie on
    the path. For the cell's transfers, timed on every move (`rapid.motion.transfer`)."""
    path = np.asarray(path, dtype=float)
    moving = np.concatenate([[True], np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)])
    path = path[moving]
    if len(path) == 1:
        zero = np.zeros((1, 7))
        return Trajectory(np.zeros(1), path.copy(), zero, zero.copy(), "none")
    seg = _Segments(path, spec.qd_max, spec.qdd_max)
    t, q, qd, qdd = _sample(seg, seg.duration, 1.0, dt_s)
    q[0], q[-1] = path[0], path[-1]
    qd[0] = qd[-1] = 0.0
    return Trajectory(t, q, qd, qdd, "trapezoid")


def time_parameterize(
    spec: CellSpec,
    path: np.ndarray,
    *,
    method: Literal["auto", "toppra", "trapezoid"] = "auto",
    dt_s: float = DEFAULT_DT_S,
    max_knot_step: float = 0.05,
) -> Trajectory:
    """A `Trajectory` through `path` `(N, 7)` within `spec.qd_max` / `spec.qdd_max`, at rest at
    both ends. `auto` uses the trapezoid for a single segment (it is time-optimal there) and
    TOPP-RA otherwise.

    Raises:
        PlanningError: the path is malformed or no parameterisation meets the limits.
    """
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 7 or len(path) < 1:
        raise PlanningError(f"path needs shape (N, 7), N >= 1, got {path.shape}")
    if not np.all(np.isfinite(path)):
        raise PlanningError("path contains NaN or inf")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise PlanningError(f"dt_s must be > 0, got {dt_s}")
    moving = np.concatenate([[True], np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)])
    path = path[moving]
    zero = np.zeros((1, 7))
    if len(path) == 1:
        return Trajectory(np.zeros(1), path.copy(), zero, zero.copy(), "none")
    vmax, amax = spec.qd_max, spec.qdd_max
    if method == "auto":
        method = "trapezoid" if len(path) == 2 else "toppra"
    fn = duration = None
    used = method
    if method == "toppra":
        fn = _toppra(path, vmax * _LIMIT_SLACK, amax * _LIMIT_SLACK, max_knot_step)
        if fn is not None and _excess(fn, vmax, amax, dt_s) > 1.05:
            # Overshoot between grid points: a grid on every knot usually removes most of it.
            fine = _toppra(path, vmax * _LIMIT_SLACK, amax * _LIMIT_SLACK, max_knot_step, True)
            if fine is not None and fine.duration * _excess(fine, vmax, amax, dt_s) < (
                fn.duration * _excess(fn, vmax, amax, dt_s)
            ):
                fn = fine
        if fn is not None:
            duration = fn.duration
        else:
            used = "trapezoid"
    elif method != "trapezoid":
        raise PlanningError(f"unknown time-parameterisation method {method!r}")
    if fn is None:
        seg = _Segments(path, vmax, amax)
        fn, duration = seg, seg.duration
    # Verify on the output samples and on a grid 2x denser; slow down uniformly where needed.
    k = 1.0
    for _ in range(6):
        t, q, qd, qdd = _sample(fn, duration, k, dt_s)
        # A spline through a path that touches a joint limit can overshoot it by a hair.
        q = np.clip(q, spec.q_lower, spec.q_upper)
        _, _, qd4, qdd4 = _sample(fn, duration, k, dt_s / 2)
        q[0], q[-1] = path[0], path[-1]
        qd[0] = qd[-1] = 0.0
        out = Trajectory(t, q, qd, qdd, used if k == 1.0 else f"{used}+scaled")
        r = limit_ratios(spec, out)
        v_ratio = max(r["qd"], r["qd_fd"], float(np.max(np.abs(qd4) / vmax)))
        a_ratio = max(r["qdd"], r["qdd_fd"], float(np.max(np.abs(qdd4) / amax)))
        ratio = max(v_ratio, math.sqrt(a_ratio))
        if ratio <= 1.0:
            break
        k *= ratio / _LIMIT_SLACK
    else:  # pragma: no cover - each pass divides the excess by the ratio itself
        raise PlanningError(f"time parameterisation exceeds the limits: {r}")
    return out
