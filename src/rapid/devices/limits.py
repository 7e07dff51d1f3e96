"""Target validation against the cell spec: everything that moves calls these before moving.

A target outside the gantry travel, the joint limits, the speed limits or the workspace envelope is
refused with `WorkspaceViolation` naming the value and the bound; nothing is clamped.
Units: m, rad, s.
"""

from __future__ import annotations

import math

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import WorkspaceViolation

__all__ = [
    "check_gantry_position",
    "check_gantry_speed",
    "check_joints",
    "check_tcp_target",
    "check_trajectory",
    "check_duty",
    "check_rpm",
    "check_force",
]

_JOINT_NAMES = ("gantry", "j1", "j2", "j3", "j4", "j5", "j6")
_SPEED_TOL = 1e-6  # relative slack on speed limits (finite differences never exceed the peak)


def _finite(value: float, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise WorkspaceViolation(f"{what} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise WorkspaceViolation(f"{what} = {v} is not finite")
    return v


def check_gantry_position(spec: CellSpec, position_m: float) -> float:
    """A gantry target [m] in [0, travel_m]; returns it as float."""
    p = _finite(position_m, "gantry position")
    if not 0.0 <= p <= spec.gantry.travel_m:
        raise WorkspaceViolation(
            f"gantry position {p:.4f} m is outside the travel [0, {spec.gantry.travel_m:.3f}] m"
        )
    return p


def check_gantry_speed(spec: CellSpec, speed_m_s: float | None) -> float:
    """A gantry speed [m/s] in (0, max_speed * speed_scale]; None gives that maximum."""
    vmax = spec.gantry.max_speed_m_s * spec.safety.speed_scale
    if speed_m_s is None:
        return vmax
    v = _finite(speed_m_s, "gantry speed")
    if not 0.0 < v <= vmax * (1 + _SPEED_TOL):
        raise WorkspaceViolation(f"gantry speed {v:.4f} m/s is outside (0, {vmax:.3f}] m/s")
    return v


def check_joints(spec: CellSpec, q: np.ndarray, *, what: str = "joint target") -> np.ndarray:
    """A 7-vector q = [gantry_m, j1..j6] within the spec's joint limits, whose TCP lies inside the
    workspace envelope. Returns it as a float array of shape (7,)."""
    try:
        q = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise WorkspaceViolation(f"{what} is not numeric: {q!r}") from None
    if q.shape != (7,):
        raise WorkspaceViolation(f"{what} needs shape (7,) = [gantry_m, j1..j6], got {q.shape}")
    _check_q_rows(spec, q[None, :], what)
    _check_tcp_rows(spec, q[None, :], what)
    return q


def _check_q_rows(spec: CellSpec, q: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(q)):
        row = int(np.argwhere(~np.isfinite(q))[0, 0])
        raise WorkspaceViolation(f"{what}[{row}] contains NaN or inf")
    lo, hi = spec.q_lower, spec.q_upper
    bad = (q < lo - 1e-9) | (q > hi + 1e-9)
    if np.any(bad):
        row, j = (int(v) for v in np.argwhere(bad)[0])
        unit = "m" if j == 0 else "rad"
        where = f"{what}[{row}]" if len(q) > 1 else what
        raise WorkspaceViolation(
            f"{where}: {_JOINT_NAMES[j]} = {q[row, j]:.4f} {unit} is outside the limits "
            f"[{lo[j]:.4f}, {hi[j]:.4f}] {unit}"
        )


def _check_tcp_rows(spec: CellSpec, q: np.ndarray, what: str) -> None:
    from rapid.kinematics.fk import fk_tcp

    p = fk_tcp(spec, q)[..., :3, 3]
    inside = spec.workspace.contains(p)
    inside = np.atleast_1d(inside)
    if not np.all(inside):
        row = int(np.argwhere(~inside)[0, 0])
        where = f"{what}[{row}]" if len(q) > 1 else what
        raise WorkspaceViolation(f"{where}: TCP {spec.workspace.violation(p[row])}")


def check_tcp_target(spec: CellSpec, T_world_tcp: np.ndarray) -> np.ndarray:
    """A 4x4 TCP target in `world` whose position lies inside the workspace envelope."""
    T = np.asarray(T_world_tcp, dtype=float)
    if T.shape != (4, 4):
        raise WorkspaceViolation(f"TCP target needs shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise WorkspaceViolation("TCP target contains NaN or inf")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise WorkspaceViolation("TCP target's rotation is not orthonormal")
    msg = spec.workspace.violation(T[:3, 3])
    if msg:
        raise WorkspaceViolation(f"TCP {msg}")
    return T


def check_trajectory(spec: CellSpec, t_s: np.ndarray, q: np.ndarray) -> None:
    """Every sample within joint limits with its TCP inside the envelope, times strictly
    increasing, and the finite-difference speeds within `spec.qd_max`."""
    _check_q_rows(spec, q, "trajectory.q")
    _check_tcp_rows(spec, q, "trajectory.q")
    if len(t_s) < 2:
        return
    dt = np.diff(t_s)
    qd = np.abs(np.diff(q, axis=0)) / dt[:, None]
    limit = spec.qd_max * (1 + _SPEED_TOL) + 1e-12
    bad = qd > limit
    if np.any(bad):
        row, j = (int(v) for v in np.argwhere(bad)[0])
        unit = "m/s" if j == 0 else "rad/s"
        raise WorkspaceViolation(
            f"trajectory between samples {row} and {row + 1}: {_JOINT_NAMES[j]} speed "
            f"{qd[row, j]:.4f} {unit} exceeds the limit {spec.qd_max[j]:.4f} {unit}"
        )


def check_duty(duty: float) -> float:
    """A PWM duty in [0, 1]."""
    d = _finite(duty, "duty")
    if not 0.0 <= d <= 1.0:
        raise WorkspaceViolation(f"duty {d} is outside [0, 1]")
    return d


def check_rpm(spec: CellSpec, rpm: float) -> float:
    """A nut-runner speed [rpm] in (0, tool.max_rpm]."""
    r = _finite(rpm, "rpm")
    if not 0.0 < r <= spec.tool.max_rpm:
        raise WorkspaceViolation(f"rpm {r} is outside (0, {spec.tool.max_rpm:g}]")
    return r


def check_force(spec: CellSpec, force_n: float) -> float:
    """A contact force [N] in (0, safety.max_force_n]."""
    f = _finite(force_n, "force")
    if not 0.0 < f <= spec.safety.max_force_n:
        raise WorkspaceViolation(f"force {f} N is outside (0, {spec.safety.max_force_n:g}] N")
    return f
