"""`Cell`: the devices a session drives (arm on its gantry, nut-runner, camera) and its clock.

The same object wraps the real drivers or the twin's devices (`rapid.run.twin_cell`); skills see
only the `rapid.devices` interfaces, never the twin's world. `solve` is the one place a
Cartesian target becomes a configuration (envelope check, the closed-form 7-DoF IK
`rapid.kinematics.GantryIK`), `move_to_joints` the one place a joint motion is made; their
durations are added to the clock. Two motion modes (`Cell.motion_mode`):

- `"planned"` (the default, `DEFAULT_MOTION`): the first IK candidate the collision model
  accepts (with the task's approach or the servo's neighbourhood free where asked, and a pose on a
  head one the arm can lift off); transfers planned and checked
  (`rapid.motion.transfer.CellMotion`) in gantry-only and arm-only phases (the real arm driver
  cannot coordinate the two), timed within the joint limits and executed as trajectories;
  straight lines checked before they run (docs/motion.md, "The cell's motions").
- `"direct"`: the closest IK family, synchronised rest-to-rest joint moves within the spec's
  limits, unchecked against the collision model (the tranche before planned motion; it moves the
  gantry and the arm together, which the real cell's arm driver refuses: twin only).

`motion_stats` keeps what planning and each kind of motion cost.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.devices.interfaces import Arm, Camera, Gantry, JointTrajectory, NutRunner
from rapid.errors import PlanningError, UnreachableError, WorkspaceViolation
from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES
from rapid.skills.clock import CellClock

__all__ = ["DEFAULT_MOTION", "MOTION_MODES", "Cell", "MotionStats", "joint_move"]


def joint_move(
    spec: CellSpec, q_from: np.ndarray, q_to: np.ndarray, speed_scale: float = 1.0
) -> JointTrajectory:
    """The synchronised rest-to-rest joint move the cell commands between two configurations,
    within the spec's speed and acceleration limits (scaled by `speed_scale`)."""
    from rapid.motion.trapezoid import trapezoid_trajectory

    return trapezoid_trajectory(spec, q_from, q_to, speed_scale)


@dataclass
class Cell:
    """The devices of one cell (connected by the caller or by `connect()`).

    arm: the arm + gantry (`Arm`); nutrunner: the tool (`NutRunner`); camera: the wrist RGB-D
    camera (None: no vision); gantry: the linear axis as its own device where the cell exposes it
    (the arm moves it as joint 0 either way); clock: the cell's time; extras: anything the builder keeps alive
    (simulators, the twin's world for its own wiring); closers: called by `close()`.
    """

    spec: CellSpec
    arm: Arm
    nutrunner: NutRunner
    camera: Camera | None = None
    gantry: Gantry | None = None
    clock: CellClock = field(default_factory=CellClock)
    extras: dict[str, Any] = field(default_factory=dict)
    closers: list = field(default_factory=list)
    roi_camera: Camera | None = None
    tickers: list = field(default_factory=list)
    cover_shape: Any = None
    """The pack model's cover for the collision checks (`rapid.cell.mjcf.CoverShape`; None: a
    flat box at the pack's height)."""
    cover_in_place: bool = True
    """Whether the top cover is on the pack now (the removal skills set it from the store)."""
    motion_mode: str = DEFAULT_MOTION
    """How the cell moves: "direct" or "planned" (module docstring; `MOTION_MODES`)."""
    split_gantry: bool = True
    """Transfers in gantry-only and arm-only phases (the real cell's drivers cannot move both at
    once); False: coordinated moves (the twin can; a measurement)."""
    motion_stats: MotionStats = field(default_factory=lambda: MotionStats())
    _ik: Any = None
    _motions: dict = field(default_factory=dict)

    @property
    def simulated(self) -> bool:
        return self.clock.simulated

    def wait(self, seconds: float, what: str = "unscrew") -> None:
        """Let `seconds` of cell time pass: simulated devices advance, real ones are waited for."""
        if self.clock.simulated:
            for tick in self.tickers:
                tick(seconds)
        else:
            import time

            time.sleep(seconds)
        self.clock.add(seconds, what)

    def connect(self) -> Cell:
        for d in (self.arm, self.nutrunner, self.camera):
            if d is not None:
                d.connect()
        return self

    def halt(self) -> None:
        """Stop every moving device now (errors swallowed so each one is reached)."""
        for d in (self.nutrunner, self.arm):
            try:
                if d.is_connected:
                    d.stop()
            except Exception:  # noqa: BLE001
                pass

    def close(self) -> None:
        self.halt()
        for d in (self.roi_camera, self.camera, self.nutrunner, self.arm):
            if d is not None:
                with contextlib.suppress(Exception):
                    d.disconnect()
        for fn in reversed(self.closers):
            with contextlib.suppress(Exception):
                fn()
        self.closers.clear()

    # ---- motion helpers -------------------------------------------------------------------------
    def ik(self):
        if self._ik is None:
            from rapid.kinematics.gantry import GantryIK

            self._ik = GantryIK(self.spec)
        return self._ik

    def motion(self):
        """The cell's checks and transfers (`rapid.motion.transfer.CellMotion`) on the collision
        model of the cover's state now (`cover_in_place`; the cover's shape `cover_shape`), the
        margin `DEFAULT_MARGIN_M`, the parts not obstacles (the approach ends above the head;
        the force-mode descent is what touches it)."""
        key = bool(self.cover_in_place)
        m = self._motions.get(key)
        if m is None:
            from rapid.motion.collision import DEFAULT_MARGIN_M, CollisionModel
            from rapid.motion.transfer import CellMotion

            cover = (self.cover_shape or True) if key else False
            model = CollisionModel(
                self.spec, cover=cover, margin_m=DEFAULT_MARGIN_M, parts_collide=False
            )
            m = self._motions[key] = CellMotion(
                self.spec, model, cover=cover, split=self.split_gantry
            )
        return m

    def solve(
        self,
        T_world_tcp: np.ndarray,
        q_from: np.ndarray | None = None,
        *,
        closest: bool = True,
        approach_to: np.ndarray | None = None,
        neighbourhood_m: float = 0.0,
        then: np.ndarray | None = None,
    ) -> np.ndarray:
        """The joint solution for a TCP target in `world` that the collision model accepts:
        with `closest` the quickest to reach from `q_from` (the arm's current configuration by
        default), else the IK's own ranking (clearance, triangle area, joint distance); with
        `approach_to` (a contact pose) the straight approach and descent to it must be free as
        well, with `neighbourhood_m` the TCP moved that far sideways (a servo's steps); with
        `then` (the TCP pose the arm goes to next, a view's hover) the quickest to reach and
        to move on from and back (planned motion: a hover the arm reaches without the
        gantry saves the gantry-only phase). `WorkspaceViolation` outside the envelope,
        `UnreachableError` without such a solution."""
        args = (T_world_tcp, q_from, closest, approach_to, neighbourhood_m, then)
        if self.motion_mode != "planned":
            return self._solve(*args)
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self._solve(*args)
        finally:
            self.motion_stats.add_plan(time.perf_counter() - t0, time.thread_time() - c0)

    def _solve(
        self, T_world_tcp, q_from, closest, approach_to, neighbourhood_m, then
    ) -> np.ndarray:
        why = self.spec.workspace.violation(np.asarray(T_world_tcp)[:3, 3])
        if why is not None:
            raise WorkspaceViolation(why)
        q0 = self.arm.joint_positions() if q_from is None else np.asarray(q_from, dtype=float)
        res = self.ik().solve(T_world_tcp, q0)
        if not res:  # beyond the candidates' window: centre them on the target instead
            q1 = np.array(q0, dtype=float)
            x = float(np.asarray(T_world_tcp)[0, 3]) - self.spec.gantry.origin.position.x
            q1[0] = float(np.clip(x, 0.0, self.spec.gantry.travel_m))
            res = self.ik().solve(T_world_tcp, q1)
        if not res:
            raise UnreachableError(
                f"no valid joint solution for the TCP at {np.round(T_world_tcp[:3, 3], 4).tolist()}"
            )
        if self.motion_mode != "planned":
            # the closest valid configuration keeps the arm's family: short, predictable moves;
            # a view (the servo's neighbourhood) takes the IK's ranking, which keeps the arm out
            # of the camera's view
            if not closest or neighbourhood_m > 0:
                return res.best
            return res.q[int(np.argmin(res.joint_distance))]
        motion = self.motion()
        # the first accepted candidate in that order, with no preference for one reached by
        # straight segments (as the scan's views have): the servo's reference cancels the arm's
        # kinematic error of the family its views and tasks share, and that preference changes
        # the family from one fastener to the next (2.0 mm at contact instead of < 1.2 mm,
        # tests/integration/skills/test_skills_servo_reference.py)
        order = motion.order(res, q0, "time" if closest else "ik")
        if then is not None and closest:
            order = self._order_with_next(res, q0, order, then)
        for i in order:
            q = res.q[i]
            # a bare pose (a jog, a taught pose on a head) may rest on a head; a task's hover
            # and a view must be free of the heads' zone
            resting = approach_to is None and neighbourhood_m <= 0
            if not motion.config_ok(q, resting=resting):
                continue
            if resting and not motion.config_ok(q) and motion.lift_off(q) is None:
                continue  # on a head, and only to be left by folding the arm onto its tool
            if approach_to is not None and not motion.task_ok(q, approach_to):
                continue
            if neighbourhood_m > 0 and not motion.neighbourhood_ok(q, neighbourhood_m):
                continue
            return q.copy()
        raise UnreachableError(
            f"no collision-free joint solution for the TCP at "
            f"{np.round(T_world_tcp[:3, 3], 4).tolist()} ({len(res)} IK candidates)"
        )

    THEN_CANDIDATES = 8
    """How many of the quickest candidates `solve(then=...)` weighs by the move on from them."""

    def _order_with_next(self, res, q0: np.ndarray, order, T_next: np.ndarray) -> list[int]:
        """`order`'s first `THEN_CANDIDATES` re-ranked by the time to reach each plus twice the
        quickest move on to `T_next` from it (the IK's solutions there, unchecked: the next
        solve checks its own; twice: from a view's hover the arm comes back, to the view for
        the post-check or to the next one nearby); the rest after them as they were."""
        motion = self.motion()
        head, rest = list(order[: self.THEN_CANDIDATES]), list(order[self.THEN_CANDIDATES :])
        reach = motion.transfer_estimate_s(q0, res.q[head])
        total = []
        for k, i in enumerate(head):
            nxt = self.ik().solve(T_next, res.q[i])
            on = motion.transfer_estimate_s(res.q[i], nxt.q).min() if len(nxt) else math.inf
            total.append(reach[k] + 2.0 * on)
        ranked = [head[k] for k in np.argsort(total, kind="stable")]
        return ranked + rest

    def move_to_pose(self, T_world_tcp: np.ndarray, *, speed_scale: float = 1.0) -> float:
        """Planned move to the TCP target; returns its duration [s] (added to the clock)."""
        q = self.solve(T_world_tcp)
        return self.move_to_joints(q, speed_scale=speed_scale)

    def move_to_joints(
        self, q: np.ndarray, *, speed_scale: float = 1.0, label: str = "transfer"
    ) -> float:
        """The planned transfer to `q` (`CellMotion.plan`: checked in the collision model,
        gantry-only and arm-only phases where both move, each timed within the joint limits and
        scaled by `speed_scale`), executed phase by phase as joint trajectories; returns its
        duration [s] (added to the clock). `PlanningError` (nothing moves) without a route."""
        if not (math.isfinite(speed_scale) and 0 < speed_scale <= 1):
            raise WorkspaceViolation(f"speed_scale must be in (0, 1], got {speed_scale}")
        q = np.asarray(q, dtype=float)
        if np.array_equal(q, self.arm.joint_positions()):
            return 0.0  # already there (a view reached ahead of time)
        if self.motion_mode != "planned":
            return self._direct_move(q, speed_scale, label)
        c0 = time.thread_time()
        plan = self.motion().plan(self.arm.joint_positions(), q)
        self.motion_stats.add_transfer(plan, label, speed_scale, time.thread_time() - c0)
        total = 0.0
        for phase in plan.phases:
            traj = phase.trajectory.joint_trajectory()
            if speed_scale != 1.0:
                traj = JointTrajectory(traj.t_s / speed_scale, traj.q)
            self.arm.execute_trajectory(traj)
            self.clock.add(traj.duration_s, "motion")
            total += traj.duration_s
        return total

    TRANSFER_LIFT_M = 0.15

    def _direct_move(self, q: np.ndarray, speed_scale: float, label: str) -> float:
        """The direct mode's move: one synchronised joint trapezoid; where its straight joint
        interpolation would leave the envelope, the TCP goes up `TRANSFER_LIFT_M` first, across
        in joint space, and down again on straight lines."""
        traj = joint_move(self.spec, self.arm.joint_positions(), q, speed_scale)
        try:
            self.arm.execute_trajectory(traj)
        except WorkspaceViolation:
            return self._lifted_transfer(q, speed_scale)
        self.clock.add(traj.duration_s, "motion")
        self.motion_stats.add_time(label, traj.duration_s)
        return traj.duration_s

    def _lifted_transfer(self, q: np.ndarray, speed_scale: float) -> float:
        from rapid.kinematics.fk import fk_tcp

        lift = np.array([0.0, 0.0, self.TRANSFER_LIFT_M])
        top = self.spec.workspace.max.array() - 0.01
        up = self.arm.T_world_tcp()
        up[:3, 3] = np.minimum(up[:3, 3] + lift, top)
        t = self.move_linear(up, self.spec.safety.max_tcp_speed_m_s * 0.5, label="transfer lift")
        above = fk_tcp(self.spec, q)
        T_goal = above.copy()
        above[:3, 3] = np.minimum(above[:3, 3] + lift, top)
        traj = joint_move(self.spec, self.arm.joint_positions(), self.solve(above), speed_scale)
        self.arm.execute_trajectory(traj)
        self.clock.add(traj.duration_s, "motion")
        self.motion_stats.add_time("transfer", traj.duration_s)
        t += traj.duration_s
        return t + self.move_linear(
            T_goal, self.spec.safety.max_tcp_speed_m_s * 0.5, "transfer lift"
        )

    def move_linear(
        self, T_world_tcp: np.ndarray, speed_m_s: float, label: str = "linear"
    ) -> float:
        """Straight TCP line (gantry fixed), checked first in the collision model
        (`CellMotion.line_ok`; `PlanningError`, nothing moves, where it is not free); returns the
        distance / speed estimate of its time."""
        ok = True
        if self.motion_mode == "planned":
            t0, c0 = time.perf_counter(), time.thread_time()
            q_now = self.arm.joint_positions()
            ok = self.motion().line_ok(q_now, np.asarray(T_world_tcp, dtype=float))
            self.motion_stats.add_plan(time.perf_counter() - t0, time.thread_time() - c0)
        if not ok:
            raise PlanningError(
                f"{label}: the straight line to {np.round(T_world_tcp[:3, 3], 4).tolist()} is "
                "not free in the collision model"
            )
        p0 = self.arm.T_world_tcp()[:3, 3]
        self.arm.move_linear(T_world_tcp, speed_m_s)
        dist = float(np.linalg.norm(np.asarray(T_world_tcp)[:3, 3] - p0))
        t = dist / speed_m_s
        self.clock.add(t, "motion")
        self.motion_stats.add_time(label, t)
        return t


@dataclass
class MotionStats:
    """What the cell's motions cost: wall time of each planned choice or transfer [s]
    (`plan_s`), simulated time by purpose [s] (`time_s`: transfers by label, linear moves by
    label), the transfers' split against the coordinated move (`split_s`, `coordinated_s`),
    and how the transfers were routed (`routes`)."""

    plan_s: list = field(default_factory=list)
    plan_cpu_s: list = field(default_factory=list)
    """The same, in the planning thread's CPU time [s] (what the wall time is on an idle machine)."""
    time_s: dict = field(default_factory=dict)
    split_s: float = 0.0
    coordinated_s: float = 0.0
    routes: dict = field(default_factory=dict)
    by_part: dict = field(default_factory=dict)
    by_part_cpu: dict = field(default_factory=dict)
    """Wall time of planning per part, all its attempts (the removal skills fill it) [s]."""
    log: list = field(default_factory=list)
    """One row per transfer: (label, route, duration [s], coordinated duration [s], gantry
    travel [m]); kept for the reports of where the time goes."""

    def add_plan(self, seconds: float, cpu_s: float | None = None) -> None:
        self.plan_s.append(float(seconds))
        self.plan_cpu_s.append(float(seconds if cpu_s is None else cpu_s))

    def add_time(self, label: str, seconds: float) -> None:
        self.time_s[label] = self.time_s.get(label, 0.0) + float(seconds)

    def add_transfer(
        self, plan, label: str, speed_scale: float, cpu_s: float | None = None
    ) -> None:
        self.add_plan(plan.plan_s, cpu_s)
        self.add_time(label, plan.duration_s / speed_scale)
        self.split_s += plan.duration_s / speed_scale
        self.coordinated_s += plan.coordinated_s / speed_scale
        self.routes[plan.route] = self.routes.get(plan.route, 0) + 1
        travel = 0.0
        if plan.phases:
            travel = abs(float(plan.phases[-1].path[-1, 0] - plan.phases[0].path[0, 0]))
        self.log.append(
            (label, plan.route, plan.duration_s / speed_scale, plan.coordinated_s, travel)
        )

    def as_json(self) -> dict:
        import statistics

        return {
            "planned": len(self.plan_s),
            "plan_ms_median": round(1000 * statistics.median(self.plan_s), 3)
            if self.plan_s
            else None,
            "plan_s_total": round(sum(self.plan_s), 4),
            "plan_ms_per_part_median": round(1000 * statistics.median(self.by_part.values()), 3)
            if self.by_part
            else None,
            "plan_cpu_ms_median": round(1000 * statistics.median(self.plan_cpu_s), 3)
            if self.plan_cpu_s
            else None,
            "plan_cpu_ms_per_part_median": round(
                1000 * statistics.median(self.by_part_cpu.values()), 3
            )
            if self.by_part_cpu
            else None,
            "time_s": {k: round(v, 3) for k, v in sorted(self.time_s.items())},
            "split_s": round(self.split_s, 3),
            "coordinated_s": round(self.coordinated_s, 3),
            "routes": dict(sorted(self.routes.items())),
        }
