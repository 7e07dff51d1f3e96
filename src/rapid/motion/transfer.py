"""The cell's own motions, checked and planned: configuration choices and transfers.

`CellMotion(spec, model)` is what the skills' cell (`rapid.skills.cell.Cell`) moves by:

- `config_ok(q)` / `segment_ok(qa, qb)` / `path_ok(path)`: the collision model (its margin,
  cover, parts) and the workspace envelope, sampled so that no robot point moves more than the
  model's resolution between samples (`CollisionModel.segment_samples` with the local lever arms).
  One contact inside the margin is accepted, at a configuration and along a segment: the socket
  within the margin of the cover without touching it (signed distance >= 0), which is where a
  socket resting on a fastener head (4 mm tall, the margin 5 mm) or taught on one stands.
- `order(res, q_from, how)`: the IK's candidates in the order the cell tries them: by the
  estimated duration of the transfer from `q_from` (`"time"`, gantry and arm phases in sequence
  where the move is split) or by the IK's own ranking (`"ik"`, the view poses: the same rule on
  every fastener, so the servo's reference view and the later views share the arm's family).
- `task_ok(q_hover, T_contact)`: a task configuration the whole task is free from: the hover
  configuration, the straight approach down to the contact pose (the linear move, then the
  force-mode descent; IK every 5 mm, gantry fixed, no branch jump) and the contact itself.
- `neighbourhood_ok(q, reach_m)`: the configuration and the TCP moved by `reach_m` along the
  world's x and y (the servo's steps around a view pose) all free.
- `direct_route_ok(q0, q1)`: whether the transfer has a route of straight segments (no detour,
  no search): what the cell prefers when it chooses among free configurations.
- `plan(q0, q1) -> TransferPlan`: the transfer between two configurations. The real gantry is
  commanded point to point and the UR driver refuses a segment that moves the gantry and the arm
  together (`rapid.devices.ur16e`), so with `split=True` a transfer that moves both is planned as
  a gantry-only phase and arm-only phases, the arm held in a posture free along the whole travel:
  the gantry first (the arm in its start posture, the TCP at the retract height), else the arm
  first (its goal posture), else the TCP lifted 0.1 / 0.2 / 0.3 m first, else the arm in its
  home posture. An arm-only phase whose straight joint segment is blocked takes a detour: the
  wrist joints first, or the shoulder and elbow first, or up and over (the TCP lifted above both
  ends by the same heights, across, down); only then is it planned by RRT-Connect with the gantry
  pinned (seeded by its ends, on a budget of extensions: the same query gives the same path). A phase of one segment is timed rest-to-rest
  (time-optimal); through via points TOPP-RA blends them where its samples check, else
  rest-to-rest at each vertex (`rapid.motion.timing`), always within the joint speed and
  acceleration limits.
  `TransferPlan.coordinated_s` is what the direct coordinated move (both together) would take,
  the cost of the split being the difference.

Units: m, rad, s. `q = [gantry_m, j1..j6]`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from rapid.cell.mjcf import CoverShape
from rapid.cell.spec import CellSpec
from rapid.errors import PlanningError
from rapid.kinematics.fk import fk_tcp
from rapid.kinematics.gantry import GantryIK, IKResult, IKWeights
from rapid.motion.collision import CollisionModel, bisection_order
from rapid.motion.timing import Trajectory, rest_to_rest, time_parameterize
from rapid.motion.validity import StateValidity

__all__ = ["CellMotion", "Phase", "TransferPlan", "move_duration_s"]

_BRANCH_JUMP_RAD = 0.2
VIA_LIFTS_M = (0.10, 0.20, 0.30)
"""How far up the TCP goes, in turn, to pass over what blocks a straight joint move [m]."""
LEAVE_LIFTS_M = (0.05, 0.02, 0.10)
"""How far up the TCP goes, in turn, to leave (or reach) a configuration resting on a head: the
hover height first, from which transfers run as between hover poses [m]."""
_STILL = 1e-9
TOUCH_M = 0.003
"""The end of a task's approach check above the head's estimate: below it the force-mode descent
touches the head [m]."""
DESCENT_PAST_M = 0.02
"""How far past the head's estimate a force-mode descent may carry the socket (a head missed, the
cover under it; the twin's force travel ends 2 cm past a head estimated 1 cm below the approach
pose) [m]: a task's arm must stay clear of its own tool down there too."""
HEADS_ZONE_M = 0.012
"""The layer above the cover the fastener heads stand in (the tallest 10 mm, plus 2 mm) [m]:
free motion keeps the margin from its top; only a contact pose and the lines along a fastener's
axis enter it."""
SEARCH_STEP = 0.6
"""RRT-Connect's extension [rad; the gantry weighted 2 rad per m]."""
SEARCH_ITERATIONS = 3000
"""RRT-Connect's budget of extensions."""


def _branch(tree, k: int) -> list[np.ndarray]:
    """The configurations from node `k` back to the tree's root."""
    nodes, parents = tree
    out = []
    while k != -1:
        out.append(nodes[k])
        k = parents[k]
    return out


def move_duration_s(spec: CellSpec, dq: np.ndarray) -> np.ndarray:
    """Duration [s] of the time-optimal synchronised rest-to-rest move(s) `dq (..., 7)` within
    `spec.qd_max` / `spec.qdd_max` (the profile `time_parameterize(method="trapezoid")` gives)."""
    a = np.abs(np.asarray(dq, dtype=float))
    with np.errstate(divide="ignore"):
        sd = np.min(np.where(a > 0, spec.qd_max / a, np.inf), axis=-1)
        sdd = np.min(np.where(a > 0, spec.qdd_max / a, np.inf), axis=-1)
    moving = np.isfinite(sd)
    sd, sdd = np.where(moving, sd, 1.0), np.where(moving, sdd, 1.0)
    tri = sd**2 / sdd >= 1.0
    T = np.where(tri, 2.0 * np.sqrt(1.0 / sdd), 1.0 / sd + sd / sdd)
    return np.where(moving, T, 0.0)


@dataclass(frozen=True)
class Phase:
    """One executed piece of a transfer: `kind` "gantry" (joint 0 only), "arm" (joints 1-6
    only) or "joint" (both, unsplit); the checked path `(N, 7)`; its timed trajectory."""

    kind: str
    path: np.ndarray
    trajectory: Trajectory

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


@dataclass(frozen=True)
class TransferPlan:
    """A planned transfer: its phases in order, the wall time of planning [s], the duration of
    the direct coordinated move [s], whether RRT-Connect was needed, and how (`route`:
    "direct", "gantry first", "arm first", "via home", with "+rrt" where it searched)."""

    phases: tuple[Phase, ...]
    plan_s: float
    coordinated_s: float
    route: str

    @property
    def duration_s(self) -> float:
        return float(sum(p.duration_s for p in self.phases))


def _folded(link: str, mounted: str) -> bool:
    """`link` is one of the arm's and `mounted` the tool or the camera on its flange."""
    return link.startswith("link") and mounted.startswith(("tool_", "camera"))


class CellMotion:
    """Checks, choices and transfers on a collision model (see the module docstring).

    Args:
        spec: the cell.
        model: the collision model (its margin and cover; parts usually not obstacles: the
            approach ends at the head, the force-mode descent is what touches it).
        cover: the model's cover (for the search model, `search_margin_m`).
        split: plan gantry-only and arm-only phases (the real cell); False: coordinated moves.
        approach_step_m: spacing of the approach line's IK waypoints [m].
        search_margin_m: the margin RRT-Connect searches with (its paths then keep clear of what
            the model does not hold, such as fastener heads standing on the cover) [m].
    """

    def __init__(
        self,
        spec: CellSpec,
        model: CollisionModel,
        *,
        cover: bool | CoverShape = True,
        split: bool = True,
        approach_step_m: float = 0.005,
        search_margin_m: float = 0.015,
    ) -> None:
        self.spec = spec
        self.model = model
        self._cover = cover
        self.split = bool(split)
        self.approach_step_m = float(approach_step_m)
        self.strict_model = self._heads_zone_model(model, cover)
        self.validity = StateValidity(self.strict_model)
        self.search_margin_m = float(search_margin_m)
        self._search_validity: StateValidity | None = None
        self._ws_lo = spec.workspace.min.array()
        self._ws_hi = spec.workspace.max.array()
        self._lo, self._hi = self._ws_lo.tolist(), self._ws_hi.tolist()
        self._tcp = model.model.body("tcp").id
        self._line_ik = GantryIK(
            spec, weights=IKWeights(proximity=0.0, area=0.0), gantry_offsets_m=(0.0,)
        )
        names = [model.geom_name(i) for i in range(model.model.ngeom)]
        self._cover_geoms = {n for n in names if n.startswith("battery_cover")}

    def _heads_zone_model(self, model: CollisionModel, cover: bool | CoverShape) -> CollisionModel:
        """The model free motion is checked in: the cover raised by `HEADS_ZONE_M`, the layer
        the fastener heads stand in (the model holds no fasteners), so a transfer keeps the
        margin from the tallest head anywhere on the cover."""
        self._raised_cover: bool | CoverShape = cover
        if cover is False:
            return model
        H = self.spec.battery.size_m[2]
        if isinstance(cover, CoverShape):
            raised = CoverShape(
                top_z=cover.top_z + HEADS_ZONE_M,
                flange_z=cover.flange_z + HEADS_ZONE_M,
                flange_width_m=cover.flange_width_m,
                lip_m=cover.lip_m,
                wall_m=cover.wall_m,
            )
        else:
            raised = CoverShape(
                top_z=H + HEADS_ZONE_M, flange_z=H + HEADS_ZONE_M, flange_width_m=0.1
            )
        self._raised_cover = raised
        return CollisionModel(
            self.spec,
            cover=raised,
            margin_m=model.margin_m,
            resolution_m=model.resolution_m,
            parts_collide=False,
        )

    # ---- checks --------------------------------------------------------------------------------
    def _accepted(self, model: CollisionModel, resting: bool) -> bool:
        """The configuration loaded in `model`: free, or (`resting`) only the socket within the
        margin of the cover without touching it."""
        d = model.data
        mujoco.mj_collision(model.model, d)
        if d.ncon == 0:
            return True
        if not resting:
            return False
        for c in d.contact[: d.ncon]:
            g1, g2 = self.model.geom_name(c.geom1), self.model.geom_name(c.geom2)
            pair = {g1, g2}
            if (
                c.dist < 0
                or "tool_socket" not in pair
                or not (pair - {"tool_socket"}) <= (self._cover_geoms)
            ):
                return False
        return True

    def _state_ok(self, q: np.ndarray, inset: float, resting: bool) -> bool:
        """`q` (finite, (7,)) inside the envelope shrunk by `inset` and accepted (one kinematics
        pass straight on the model's data: this is the planner's inner loop). Resting: in the
        model with the cover as it is; else in the one with the heads' zone on it."""
        model = self.model if resting else self.strict_model
        m, d = model.model, model.data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        x, y, z = d.xpos[self._tcp].tolist()
        lo, hi = self._lo, self._hi
        if not (
            lo[0] + inset <= x <= hi[0] - inset
            and lo[1] + inset <= y <= hi[1] - inset
            and lo[2] + inset <= z <= hi[2] - inset
        ):
            return False
        return self._accepted(model, resting)

    def config_ok(self, q: np.ndarray, *, resting: bool = False) -> bool:
        """Inside the joint limits and the envelope, free (or, `resting`, the socket only near
        the cover: on a head)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            return False
        if np.any(q < self.spec.q_lower - 1e-9) or np.any(q > self.spec.q_upper + 1e-9):
            return False
        return self._state_ok(q, 0.0, resting)

    def segment_ok(
        self, qa: np.ndarray, qb: np.ndarray, *, ends: bool = True, resting: bool = False
    ) -> bool:
        """Every sample of the straight joint segment (ends included when `ends`), free (or,
        `resting`, the socket near the cover: a line along a fastener's axis)."""
        qa, qb = np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)
        if ends and not (
            self.config_ok(qa, resting=resting) and self.config_ok(qb, resting=resting)
        ):
            return False
        n = self._steps(qa, qb)
        if n <= 1:
            return True
        inset = 0.5 * self.model.resolution_m
        dq = qb - qa
        return all(self._state_ok(qa + (k / n) * dq, inset, resting) for k in bisection_order(n))

    def _steps(self, qa: np.ndarray, qb: np.ndarray) -> int:
        """Sub-intervals of qa -> qb that keep every robot point within the model's resolution
        of a sample (`CollisionModel.sweep_bound`): the global lever arms first (no kinematics),
        the local ones at qa where the global bound needs more than one step."""
        model = self.model
        dq = qb - qa
        n = math.ceil(float(model.sweep_bound(dq)) / model.resolution_m)
        if n <= 1:
            return 1
        local = model.local_lever_arms(qa)
        return max(1, min(n, math.ceil(float(model.sweep_bound(dq, local)) / model.resolution_m)))

    def path_ok(self, path: np.ndarray, *, resting: bool = False) -> bool:
        """Every vertex and segment of a joint polyline (`resting` as `segment_ok`)."""
        path = np.asarray(path, dtype=float)
        if not all(self.config_ok(q, resting=resting) for q in path):
            return False
        return all(
            self.segment_ok(path[i], path[i + 1], ends=False, resting=resting)
            for i in range(len(path) - 1)
        )

    # ---- choices -------------------------------------------------------------------------------
    def transfer_estimate_s(self, q_from: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """Estimated duration [s] of the transfer from `q_from` to each of `Q (n, 7)`: split
        into the gantry's and the arm's moves in sequence (or coordinated, `split=False`)."""
        dq = np.asarray(Q, dtype=float) - np.asarray(q_from, dtype=float)
        if not self.split:
            return move_duration_s(self.spec, dq)
        g, arm = dq.copy(), dq.copy()
        g[:, 1:] = 0.0
        arm[:, 0] = 0.0
        return move_duration_s(self.spec, g) + move_duration_s(self.spec, arm)

    def order(
        self, res: IKResult, q_from: np.ndarray, how: Literal["time", "ik"] = "time"
    ) -> np.ndarray:
        """Indices of `res`'s candidates in the order to try them."""
        if how == "ik":
            return np.arange(len(res))
        return np.argsort(self.transfer_estimate_s(q_from, res.q), kind="stable")

    def line_path(
        self, q0: np.ndarray, T_goal: np.ndarray, *, keep_orientation: bool = True
    ) -> np.ndarray | None:
        """The joint path `(N, 7)` of the TCP's straight line from `q0` to `T_goal` (gantry
        fixed; IK every `approach_step_m` and 0.05 rad; the orientation kept, or with
        `keep_orientation=False` turned to `T_goal`'s by slerp, as a linear move does), None
        where the IK loses the line or jumps branch."""
        T0 = fk_tcp(self.spec, q0)
        T1 = np.asarray(T_goal, dtype=float)
        p0, p1 = T0[:3, 3], T1[:3, 3]
        slerp, angle = None, 0.0
        if not keep_orientation:
            from scipy.spatial.transform import Rotation, Slerp

            angle = float(Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).magnitude())
            if angle > 1e-6:
                slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
        n = max(
            1,
            math.ceil(float(np.linalg.norm(p1 - p0)) / self.approach_step_m),
            math.ceil(angle / 0.05),
        )
        path = np.empty((n + 1, 7))
        path[0] = q0
        T = T0.copy()
        for i in range(1, n + 1):
            T[:3, 3] = p0 + (i / n) * (p1 - p0)
            if slerp is not None:
                T[:3, :3] = slerp(i / n).as_matrix()
            best = self._line_ik.solve(T, path[i - 1]).best
            if best is None or np.max(np.abs(best[1:] - path[i - 1, 1:])) > _BRANCH_JUMP_RAD:
                return None
            path[i] = best
        return path

    def line_ok(self, q0: np.ndarray, T_goal: np.ndarray) -> bool:
        """The straight TCP line from `q0` to `T_goal` stays free (a linear move: approach,
        retract, a servo step; the socket near the cover accepted, as on a seat). A start the
        model does not accept (the socket left on a head it loosened) is checked from the first
        step on."""
        path = self.line_path(q0, T_goal, keep_orientation=False)
        if path is None:
            return False
        if not self.config_ok(path[0], resting=True):
            path = path[1:]
        return self.path_ok(path, resting=True)

    def task_ok(self, q_hover: np.ndarray, T_contact: np.ndarray) -> bool:
        """The task from `q_hover` stays free: the line down to `TOUCH_M` above the contact pose
        (the socket near the cover is accepted there, see the module docstring); the last
        millimetres are the force-mode touch onto the head, which stops where the head is (an
        estimate a millimetre or two low would otherwise put the socket into the sheet)."""
        T_end = np.asarray(T_contact, dtype=float).copy()
        T_end[:3, 3] -= TOUCH_M * T_end[:3, 2]
        path = self.line_path(q_hover, T_end)
        if path is None or not self.path_ok(path, resting=True):
            return False
        # below: the descent's socket meets the head or the cover, which is its business; the
        # arm must not fold onto its tool there (a forearm within the margin of the tool's mount
        # on a descent that missed its head, taught, pack seed 9)
        T_deep = T_end.copy()
        T_deep[:3, 3] += (TOUCH_M + DESCENT_PAST_M) * T_end[:3, 2]
        deep = self.line_path(path[-1], T_deep)
        return deep is None or all(self._arm_clear(q) for q in deep[1:])

    def _arm_clear(self, q: np.ndarray) -> bool:
        """At `q`, no arm link within the margin of the tool or the camera on it (the arm folded
        onto its own tool; what the socket meets down there is the descent's business)."""
        d = self.model.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model.model, d)
        mujoco.mj_collision(self.model.model, d)
        for c in d.contact[: d.ncon]:
            a, b = self.model.geom_name(c.geom1), self.model.geom_name(c.geom2)
            if _folded(a, b) or _folded(b, a):
                return False
        return True

    def neighbourhood_ok(self, q: np.ndarray, reach_m: float) -> bool:
        """`q` and the TCP moved by `reach_m` along the world's +-x and +-y (gantry fixed)."""
        T0 = fk_tcp(self.spec, q)
        for axis in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)):
            T = T0.copy()
            T[:3, 3] += reach_m * np.asarray(axis, dtype=float)
            best = self._line_ik.solve(T, q).best
            if best is None or np.max(np.abs(best[1:] - q[1:])) > _BRANCH_JUMP_RAD:
                return False
            if not self.segment_ok(q, best):
                return False
        return True

    def direct_route_ok(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        """Whether `plan(q0, q1)` has a route of straight segments between two free
        configurations: the one joint segment where only the gantry or only the arm moves (or the
        move is not split), else the gantry first (the arm in q0's posture) or the arm first (in
        q1's). A choice of configuration that keeps this is cheap to plan (no detour, no search)
        and quick to run."""
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        dg = abs(q1[0] - q0[0]) > _STILL
        darm = bool(np.any(np.abs(q1[1:] - q0[1:]) > _STILL))
        if not (self.split and dg and darm):
            return self.segment_ok(q0, q1)
        for posture in (q0[1:], q1[1:]):
            qa, qb = np.concatenate([[q0[0]], posture]), np.concatenate([[q1[0]], posture])
            if self.segment_ok(q0, qa) and self.segment_ok(qa, qb) and self.segment_ok(qb, q1):
                return True
        return False

    # ---- transfers -----------------------------------------------------------------------------
    def _timed(self, kind: str, path: np.ndarray) -> Phase:
        """A phase timed within the limits: one segment rest-to-rest (time-optimal there); a path
        through via points blended by TOPP-RA when its samples check, else rest-to-rest at each
        vertex (exact: its samples lie on the checked path)."""
        if len(path) > 2:
            traj = time_parameterize(self.spec, path, method="toppra")
            if traj.method.startswith("toppra") and self.path_ok(traj.q):
                return Phase(kind, path, traj)
        return Phase(kind, path, rest_to_rest(self.spec, path))

    def lifted(self, q: np.ndarray, lift_m: float) -> np.ndarray | None:
        """`q` with the TCP `lift_m` higher (world z; orientation and gantry kept; the same
        branch), or None."""
        T = fk_tcp(self.spec, q)
        T[2, 3] = min(T[2, 3] + lift_m, self._ws_hi[2] - 0.01)
        best = self._line_ik.solve(T, q).best
        if best is None or np.max(np.abs(best[1:] - q[1:])) > 4 * _BRANCH_JUMP_RAD:
            return None
        return best

    def _via_paths(self, qa: np.ndarray, qb: np.ndarray):
        """Deterministic detours, in turn: the wrist first then the shoulder and elbow, the
        reverse, up and over at each of `VIA_LIFTS_M`, through the home posture."""
        wrist_first = np.concatenate([qa[:4], qb[4:]])
        yield np.stack([qa, wrist_first, qb])
        arm_first = np.concatenate([qb[:4], qa[4:]])
        yield np.stack([qa, arm_first, qb])
        for lift in VIA_LIFTS_M:
            up_a, up_b = self.lifted(qa, lift), self.lifted(qb, lift)
            if up_a is not None and up_b is not None:
                yield np.stack([qa, up_a, up_b, qb])
        # through the home posture (the arm folded up above the carriage), directly and from
        # each end's lifted configuration
        home = np.concatenate([qa[:1], self.spec.q_home()[1:]])
        yield np.stack([qa, home, qb])
        for lift in VIA_LIFTS_M[:1]:
            up_a, up_b = self.lifted(qa, lift), self.lifted(qb, lift)
            if up_a is not None and up_b is not None:
                yield np.stack([qa, up_a, home, up_b, qb])

    def _arm_path(self, qa: np.ndarray, qb: np.ndarray, pinned: bool) -> tuple[np.ndarray, bool]:
        """A checked path qa -> qb (the gantry pinned at qa's when `pinned`) and whether it
        needed a search: the straight joint segment, else a detour (`_via_paths`), else
        RRT-Connect."""
        if self.segment_ok(qa, qb):
            return np.stack([qa, qb]), False
        if not (self.config_ok(qa) and self.config_ok(qb)):
            raise PlanningError("transfer: its start or goal is not free")
        for path in self._via_paths(qa, qb):
            if pinned:
                path[:, 0] = qa[0]
            if self.path_ok(path):
                return path, False
        lower, upper = self.spec.q_lower.copy(), self.spec.q_upper.copy()
        if pinned:
            lower[0] = upper[0] = qa[0]
        validity = self._searching(qa, qb)
        path = self._search(validity, qa, qb, lower, upper)
        path = self._shortcut(validity, path)
        if pinned:
            path[:, 0] = qa[0]
        path[0], path[-1] = qa, qb
        if not self.path_ok(path):
            raise PlanningError("transfer: the searched path does not check")
        return path, True

    def _search(
        self,
        validity: StateValidity,
        qa: np.ndarray,
        qb: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray:
        """RRT-Connect in the joint space (`SEARCH_STEP` per extension), seeded by the two ends:
        the same query gives the same path, whatever the machine's load (a budget of
        `SEARCH_ITERATIONS` extensions, not of seconds). `PlanningError` when it runs out."""
        seed = int.from_bytes(np.round(np.concatenate([qa, qb]), 6).tobytes()[:8], "little")
        rng = np.random.default_rng(seed % (2**63))
        weight = np.array([2.0, 1, 1, 1, 1, 1, 1])  # a metre of gantry weighs as 2 rad
        trees = [([qa.copy()], [-1]), ([qb.copy()], [-1])]

        def nearest(tree, q):
            nodes = np.asarray(tree[0])
            return int(np.argmin(np.sum(((nodes - q) * weight) ** 2, axis=1)))

        def extend(tree, q_to):
            i = nearest(tree, q_to)
            q_from = tree[0][i]
            d = q_to - q_from
            dist = float(np.linalg.norm(d * weight))
            q_new = q_to if dist <= SEARCH_STEP else q_from + d * (SEARCH_STEP / dist)
            ok = validity.state_ok(q_new) and validity.segment_ok(q_from, q_new)
            if not ok:
                return None, False
            tree[0].append(q_new)
            tree[1].append(i)
            return len(tree[0]) - 1, dist <= SEARCH_STEP

        for it in range(SEARCH_ITERATIONS):
            a, b = trees[it % 2], trees[(it + 1) % 2]
            k, _ = extend(a, rng.uniform(lower, upper))
            if k is None:
                continue
            target = a[0][k]
            while True:  # connect the other tree towards the new node
                j, reached = extend(b, target)
                if j is None:
                    break
                if reached:
                    first, second = (a, b) if it % 2 == 0 else (b, a)
                    ka, kb = (k, j) if it % 2 == 0 else (j, k)
                    return np.stack(_branch(first, ka)[::-1] + _branch(second, kb))
        raise PlanningError(f"transfer: no path found in {SEARCH_ITERATIONS} extensions")

    def _shortcut(self, validity: StateValidity, path: np.ndarray) -> np.ndarray:
        """Greedy shortcuts: from each kept vertex, straight to the farthest one it sees."""
        out = [path[0]]
        i = 0
        while i < len(path) - 1:
            j = len(path) - 1
            while j > i + 1 and not validity.segment_ok(path[i], path[j]):
                j -= 1
            out.append(path[j])
            i = j
        return np.stack(out)

    def _searching(self, qa: np.ndarray, qb: np.ndarray) -> StateValidity:
        """The validity RRT-Connect searches with: the model at `search_margin_m` where both
        ends are valid in it, else the model's own."""
        if self._search_validity is None:
            wide = CollisionModel(
                self.spec,
                cover=self._raised_cover,
                margin_m=self.search_margin_m,
                resolution_m=self.model.resolution_m,
                parts_collide=False,
            )
            self._search_validity = StateValidity(wide)
        v = self._search_validity
        return v if v.state_ok(qa) and v.state_ok(qb) else self.validity

    def lift_off(self, q: np.ndarray) -> np.ndarray | None:
        """A free configuration straight above a resting one (the socket on a head), reached
        along a segment the socket may skim the cover on (`LEAVE_LIFTS_M`, the same branch), or
        None: a configuration on a head that the arm can only leave by folding onto its own tool
        is one to choose against (`Cell.solve`)."""
        for lift in LEAVE_LIFTS_M:
            up = self.lifted(q, lift)
            if (
                up is not None
                and self.config_ok(up, resting=False)
                and self.segment_ok(q, up, resting=True)
            ):
                return up
        return None

    def _leave(self, q: np.ndarray) -> np.ndarray:
        up = self.lift_off(q)
        if up is None:
            raise PlanningError("transfer: no free lift off the seat")
        return up

    def plan(self, q0: np.ndarray, q1: np.ndarray) -> TransferPlan:
        """The transfer q0 -> q1 (see the module docstring). `PlanningError` when no route.
        An end resting on a head (the socket near the cover) is left or reached straight up
        and down (`LEAVE_LIFTS_M`); everything between is strictly free."""
        t0 = time.perf_counter()
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        for name, q in (("start", q0), ("goal", q1)):
            if not self.config_ok(q, resting=True):
                raise PlanningError(f"transfer: its {name} is not free")
        head: list[Phase] = []
        tail: list[Phase] = []
        start, goal = q0, q1
        if not self.config_ok(q0, resting=False):
            start = self._leave(q0)
            head = [self._timed("arm", np.stack([q0, start]))]
        if not self.config_ok(q1, resting=False):
            goal = self._leave(q1)
            tail = [self._timed("arm", np.stack([goal, q1]))]
        core = self._plan(start, goal, t0)
        if not (head or tail):
            return core
        return TransferPlan(
            tuple(head) + core.phases + tuple(tail),
            time.perf_counter() - t0,
            float(move_duration_s(self.spec, q1 - q0)),
            core.route + " via lift-off",
        )

    def _plan(self, q0: np.ndarray, q1: np.ndarray, t0: float) -> TransferPlan:
        coordinated = float(move_duration_s(self.spec, q1 - q0))
        dg = abs(q1[0] - q0[0]) > _STILL
        darm = bool(np.any(np.abs(q1[1:] - q0[1:]) > _STILL))
        if not (dg or darm):
            return TransferPlan((), time.perf_counter() - t0, 0.0, "none")
        if not self.split or not dg or not darm:
            kind = "joint" if (dg and darm) else ("gantry" if dg else "arm")
            if kind == "gantry":
                if not self.segment_ok(q0, q1):
                    raise PlanningError("transfer: the gantry's travel is blocked")
                path, searched = np.stack([q0, q1]), False
            else:
                path, searched = self._arm_path(q0, q1, pinned=kind == "arm")
            route = "direct" + ("+rrt" if searched else "")
            return TransferPlan(
                (self._timed(kind, path),), time.perf_counter() - t0, coordinated, route
            )
        last: Exception | None = None
        home = self.spec.q_home()
        routes: list[tuple[str, np.ndarray | None]] = [
            ("gantry first", q0[1:]),
            ("arm first", q1[1:]),
        ]
        for lift in VIA_LIFTS_M:
            up = self.lifted(q0, lift)
            routes.append((f"gantry lifted {lift:g}", None if up is None else up[1:]))
        routes.append(("via home", home[1:]))
        for route, posture in routes:
            if posture is None:
                continue
            try:
                phases, searched = self._split(q0, q1, posture)
            except PlanningError as exc:
                last = exc
                continue
            return TransferPlan(
                tuple(phases),
                time.perf_counter() - t0,
                coordinated,
                route + ("+rrt" if searched else ""),
            )
        raise PlanningError(f"transfer: no gantry-only / arm-only route ({last})")

    def _split(
        self, q0: np.ndarray, q1: np.ndarray, posture: np.ndarray
    ) -> tuple[list[Phase], bool]:
        """Arm to `posture` at the start's gantry, gantry travel, arm to the goal."""
        qa = np.concatenate([[q0[0]], posture])
        qb = np.concatenate([[q1[0]], posture])
        if not self.segment_ok(qa, qb):
            raise PlanningError("the gantry's travel is blocked in that posture")
        phases: list[Phase] = []
        searched = False
        if np.any(np.abs(qa - q0) > _STILL):
            path, s = self._arm_path(q0, qa, pinned=True)
            phases.append(self._timed("arm", path))
            searched |= s
        phases.append(self._timed("gantry", np.stack([qa, qb])))
        if np.any(np.abs(q1 - qb) > _STILL):
            path, s = self._arm_path(qb, q1, pinned=True)
            phases.append(self._timed("arm", path))
            searched |= s
        return phases, searched
