"""State and motion validity for the planners: joint limits, the TCP inside the workspace envelope
(and, for the corridor planner, inside the corridor), and no collision (`CollisionModel`).

Motions are straight joint-space segments, sampled so that no robot point, the TCP included, moves
more than `resolution_m` between consecutive samples (a segment alone: the local sweep bound; the
segments of a path: the displacement measured at its vertices plus a curvature bound, both in
`rapid.motion.collision`); every configuration on a segment is then within `resolution_m / 2` of
a checked sample. Interior samples are checked against the envelope and the corridor shrunk by
`resolution_m / 2`, which keeps the whole segment's TCP inside them, not only the samples' TCPs.
Interior samples need no joint-limit check: the limits are a box and segments are straight.

A `StateValidity` may use a coarser `resolution_m` than its collision model's (the RRT explores at a
coarse resolution, then the final path is checked at the model's).
"""

from __future__ import annotations

import mujoco
import numpy as np

from rapid.errors import PlanningError, WorkspaceViolation
from rapid.motion.collision import CollisionModel, bisection_order
from rapid.motion.corridor import Corridor

__all__ = ["StateValidity", "JOINT_LABELS"]

JOINT_LABELS = ("gantry", "j1", "j2", "j3", "j4", "j5", "j6")


class StateValidity:
    """Validity of states and segments in `q = [gantry_m, j1..j6]`.

    Args:
        collision: the cell's collision model.
        corridor: optional TCP corridor (`Corridor`).
        resolution_m: sampling resolution [m]; default the collision model's (see the module
            docstring for what a coarser one gives up).
    """

    def __init__(
        self,
        collision: CollisionModel,
        corridor: Corridor | None = None,
        *,
        resolution_m: float | None = None,
    ) -> None:
        self.collision = collision
        self.spec = collision.spec
        self.corridor = corridor
        self.resolution_m = float(resolution_m or collision.resolution_m)
        self.lower = self.spec.q_lower
        self.upper = self.spec.q_upper
        self._lo_list = self.lower.tolist()
        self._hi_list = self.upper.tolist()
        self._ws_lo = self.spec.workspace.min.array().tolist()
        self._ws_hi = self.spec.workspace.max.array().tolist()
        self.inset_m = 0.5 * self.resolution_m
        if corridor is not None:
            self._box_R = corridor.T_world_box[:3, :3].T.tolist()
            self._box_c = corridor.T_world_box[:3, 3].tolist()
            self._box_h = corridor.half_extents_m.tolist()
        self._m = collision.model
        self._d = collision.data
        self._tcp = collision._tcp_body
        self.checks = 0

    def coarse(self, factor: float) -> StateValidity:
        """The same validity at `factor` x this resolution (for exploration)."""
        return StateValidity(self.collision, self.corridor, resolution_m=self.resolution_m * factor)

    # ---- single states (on the loaded MuJoCo data) -----------------------------------------
    def _tcp_ok(self, inset: float) -> bool:
        x, y, z = self._d.xpos[self._tcp].tolist()
        lo, hi = self._ws_lo, self._ws_hi
        if not (
            lo[0] + inset <= x <= hi[0] - inset
            and lo[1] + inset <= y <= hi[1] - inset
            and lo[2] + inset <= z <= hi[2] - inset
        ):
            return False
        if self.corridor is None:
            return True
        c, R, h = self._box_c, self._box_R, self._box_h
        dx, dy, dz = x - c[0], y - c[1], z - c[2]
        for k in range(3):
            r = R[k]
            if abs(r[0] * dx + r[1] * dy + r[2] * dz) > h[k] - inset:
                return False
        return True

    def _load_ok(self, q, inset: float) -> bool:
        """Load `q` into MuJoCo and check the TCP and collisions (not the joint limits)."""
        self.checks += 1
        d = self._d
        d.qpos[:] = q
        mujoco.mj_kinematics(self._m, d)
        if not self._tcp_ok(inset):
            return False
        mujoco.mj_collision(self._m, d)
        return d.ncon == 0

    def within_limits(self, q) -> bool:
        lo, hi = self._lo_list, self._hi_list
        return all(lo[i] <= v <= hi[i] for i, v in enumerate(q.tolist()))

    def state_ok(self, q: np.ndarray, *, inset: bool = False) -> bool:
        """Within joint limits, TCP inside the envelope (and corridor), collision-free. With
        `inset`, the TCP must keep `resolution_m / 2` inside (a vertex inside a path)."""
        q = np.asarray(q, dtype=float)
        return self.within_limits(q) and self._load_ok(q, self.inset_m if inset else 0.0)

    # ---- segments and paths -----------------------------------------------------------------
    def segment_ok(self, q_a: np.ndarray, q_b: np.ndarray, local: np.ndarray | None = None) -> bool:
        """Every interior sample of q_a -> q_b valid (inset); the endpoints are checked
        separately. `local`: lever arms at `q_a` if already known."""
        q_a = np.asarray(q_a, dtype=float)
        q_b = np.asarray(q_b, dtype=float)
        dq = q_b - q_a
        if local is None:
            local = self.collision.local_lever_arms(q_a)
        sweep = float(self.collision.sweep_bound(dq, local))
        n = int(np.ceil(sweep / self.resolution_m))
        if n <= 1:
            return True
        inset = self.inset_m
        return all(self._load_ok(q_a + (k / n) * dq, inset) for k in bisection_order(n))

    def path_ok(self, path: np.ndarray) -> bool:
        """Every vertex valid (the first and last without the inset, the others with it) and
        every segment valid."""
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 7 or not len(path):
            return False
        if not (np.all(path >= self.lower) and np.all(path <= self.upper)):
            return False
        n = len(path)
        snaps = []
        for i, q in enumerate(path):
            inset = 0.0 if i in (0, n - 1) else self.inset_m
            if not self._load_ok(q, inset):
                return False
            snaps.append(self.collision.pose_snapshot())
        if n == 1:
            return True
        X, R = (np.stack(x) for x in zip(*snaps, strict=True))
        dq = np.diff(path, axis=0)
        steps = self.collision.measured_steps(X, R, dq, self.resolution_m)
        inset = self.inset_m
        for i in np.flatnonzero(steps > 1):
            m = int(steps[i])
            for k in bisection_order(m):
                if not self._load_ok(path[i] + (k / m) * dq[i], inset):
                    return False
        return True

    # ---- diagnostics -------------------------------------------------------------------------
    def why_invalid(self, q: np.ndarray) -> str | None:
        """None when `q` is a valid state, else a message naming what is violated."""
        q = np.asarray(q, dtype=float)
        bad = (q < self.lower) | (q > self.upper)
        if np.any(bad):
            j = int(np.argmax(bad))
            unit = "m" if j == 0 else "rad"
            return (
                f"{JOINT_LABELS[j]} = {q[j]:.4f} {unit} is outside the limits "
                f"[{self.lower[j]:.4f}, {self.upper[j]:.4f}] {unit}"
            )
        free, p = self.collision.free_and_tcp(q)
        msg = self.spec.workspace.violation(p)
        if msg:
            return f"TCP {msg}"
        if self.corridor is not None and not self.corridor.contains(p):
            return f"TCP {np.round(p, 4).tolist()} is outside the corridor"
        if not free:
            c = self.collision.contacts(q)
            names = ", ".join(f"{x.geom1}-{x.geom2} ({x.distance_m * 1000:.1f} mm)" for x in c[:3])
            return f"in collision (margin {self.collision.margin_m * 1000:.1f} mm): {names}"
        return None

    def require(self, q: np.ndarray, what: str) -> None:
        """Raise when `q` is not a valid state: `WorkspaceViolation` for joint limits and the
        envelope, `PlanningError` for a collision or a corridor violation; the message names
        `what` (e.g. "goal")."""
        msg = self.why_invalid(q)
        if msg is None:
            return
        if msg.startswith("in collision") or msg.endswith("corridor"):
            raise PlanningError(f"{what}: {msg}")
        raise WorkspaceViolation(f"{what}: {msg}")
