"""Fastener removal: the paper's three strategies, retries from the current signature, escalation.

Each attempt: a task pose (taught, from the scan's memory centroid, or refined by visual
servoing), a joint move to 5 cm above, a straight line to 1 cm above, force mode at the spec's
contact force (10 N) down onto the head, the nut-runner loosening while the arm follows the
fastener up, stop, straight retract. The outcome is judged from the current profile
(`rapid.skills.unscrew`) and, when it says removed, from a post-check: the wrist camera looks
again and the head is gone. Only then does the store accept the removal (evidence); otherwise the
attempt is recorded as failed with its signature.

`servo_retry` adds, per part, retries driven by the signature (no engagement -> re-servo, then a
small spiral of offsets; cam-out -> re-servo; stall -> reset and one retry) and escalation
vision -> servo -> spiral -> ask a human, up to `RetryPolicy.max_attempts`; and it learns the
cell's systematic servo error from evidence: the median offset (in the servo view's tool frame) at
which earlier fasteners seated is applied to the next ones (`LEARN_MIN`).

Visual servoing's desired feature s* (`ServoReference`). Until the cell has a reference, s* is the
image centre: the nominal hand-eye transform puts the camera's optical axis through the head at the
standoff in the view pose. That is where a hand-eye calibration error and the arm's absolute
positioning error enter. As eye-in-hand IBVS is done in practice, the servo strategies record a
reference image once: on the first fastener whose socket seats (the current rises after the
in-rush), the motor stops, the arm follows the seated socket sideways (force mode with x and y
compliant: `comply_laterally`) so the flange is over the fastener's axis, the socket lifts off and
the arm moves to the view pose of that seat (a fixed offset in the tool frame, `seat_to_view`),
and the camera records where the head appears (`ServoReference.h_camera`: its position in the
camera frame); then the socket returns to the same seat and the attempt goes on. The reference is
saved in the store (event `skill.servo.reference`, with the plan) and a later session on the same
plan, such as a resumed run, starts with it instead of recording a new one (it holds while the
camera mount and the tool stay as they were). From then on the
servo drives the head to that image position; a converged view, moved back by the same tool-frame
offset, is a seat of the socket, whatever the hand-eye transform and, to the extent the arm's
error is the same at nearby configurations, whatever the arm's kinematic error. The approach then
keeps the view's orientation. The taught and one-shot vision strategies never use the reference.

Task-pose orientation (the paper's rule) from the centroid C = (x, y, z) expressed in the arm's
base frame at the gantry position nearest to it: z = (0, 0, -1) (socket down), y = normalise(-x, -y,
0), x = y x z. Frames: `world` unless named; units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rapid.devices.interfaces import Direction
from rapid.errors import DeviceError, KinematicsError, RapidError, WorkspaceViolation
from rapid.geometry import invert
from rapid.plan.models import PartSource
from rapid.skills.control import StopRequested
from rapid.skills.detect import MetalHeadDetector
from rapid.skills.results import AttemptRecord, RemovalOutcome, Signature, Strategy
from rapid.skills.unscrew import UnscrewParams, judge_current
from rapid.store.evidence import Evidence, PostCheck, SensorKind

__all__ = [
    "RemovalSkills",
    "ServoReference",
    "SERVO_REFERENCE_EVENT",
    "RetryPolicy",
    "ApproachParams",
    "task_pose",
    "ServoParams",
    "POST_CHECK_DEPTH_M",
    "POST_CHECK_RING_M",
]

POST_CHECK_DEPTH_M = 0.0015
"""How much deeper the ring must lie after the attempt than before it (screw heads stand 4 mm
proud, nuts more; the depth is quantised to 1 mm at the servo's standoff) [m]."""
LEARN_MIN = 3
"""Seated fasteners needed before `servo_retry` applies the learnt systematic offset."""
POST_CHECK_RING_M = (0.0045, 0.006)
"""Inner and outer radius of the ring around the fastener's axis the post-check measures (on any
head: M6 screw heads 7 mm, M8 nuts 6.5 mm in radius; outside the stud a removed nut leaves, 4 mm) [m]."""


@dataclass(frozen=True)
class ApproachParams:
    """hover_m: transfer height above the head; above_m: the paper's 1 cm; approach / retract
    speeds [m/s]; travel_m: force-mode window below `above_m`."""

    hover_m: float = 0.05
    above_m: float = 0.01
    approach_speed_m_s: float = 0.10
    retract_speed_m_s: float = 0.25


@dataclass(frozen=True)
class ServoParams:
    """Translation-only IBVS: gain lambda, convergence [px], iteration cap, the servo standoff
    (camera depth to the head) [m], the frame period [s], how far from the ROI centre a
    detection may be to count as the target [px], and whether the servo strategies record and use
    a reference image for s* (`ServoReference`; False: s* from the nominal hand-eye transform)."""

    gain: float = 0.8
    tol_px: float = 0.7
    max_iterations: int = 8
    standoff_m: float = 0.30
    frame_s: float = 1.0 / 30.0
    gate_px: float = 40.0
    use_reference: bool = True


@dataclass(frozen=True)
class ServoReference:
    """The servo's desired feature, recorded on a seated socket (see the module docstring).

    h_camera: `(3,)` the head in the camera frame at the reference view [m] (s* = its x/z, y/z;
    the depth its z); part_id: the fastener it was recorded on; T_world_seat: the commanded TCP of
    the seat (spec model); lateral_m: how far the arm moved sideways to centre on the axis."""

    h_camera: np.ndarray
    part_id: str
    T_world_seat: np.ndarray
    lateral_m: float = 0.0

    @property
    def s_star(self) -> np.ndarray:
        """The desired normalised image position (x*, y*)."""
        return self.h_camera[:2] / self.h_camera[2]


SERVO_REFERENCE_EVENT = "skill.servo.reference"
"""The store event that saves a `ServoReference` with its plan."""


@dataclass(frozen=True)
class RetryPolicy:
    """max_attempts per part; spiral_m: offsets tried around the estimate after a miss [m] (two
    rings of three, the outer turned by 60 deg: with the 6 in extension's 4.3 mm capture radius
    they cover estimates up to ~8 mm off); a second pass retries, with the learnt offset, the
    fasteners missed before it was learnt."""

    max_attempts: int = 8
    spiral_m: tuple[float, ...] = (0.0025, 0.0025, 0.0025, 0.0045, 0.0045, 0.0045)
    ask_human: bool = True


def _seated(trace, t_start_s: float, params: UnscrewParams, min_samples: int = 3) -> bool:
    """The socket has seated: after the start-up in-rush, the current has been above the load
    level for `min_samples` samples (6 ms at the board's 500 Hz: the wind-up to break-away takes
    tens of ms, so the motor stops on a seated socket before the fastener turns)."""
    from rapid.skills.unscrew import _inrush_end

    t = trace.t_s - t_start_s
    i = trace.current_a
    if len(t) == 0:
        return False
    m = t >= _inrush_end(t, i, params)
    return int(np.count_nonzero(i[m] > params.load_a)) >= min_samples


def _plausible_depth(
    Z_m: float, T_world_camera: np.ndarray, x: float, y: float, z_head_m: float
) -> float:
    """The head's depth along the camera's axis: the measured median `Z_m` unless a stray depth
    (a ghost on the metal, the cover's edge in the box) puts it more than 5 mm off the depth at
    which the ray through (x, y) meets the head's expected height `z_head_m` (world z)."""
    ray = T_world_camera[:3, :3] @ np.array([x, y, 1.0])
    if abs(ray[2]) < 1e-6:
        return Z_m
    Z_geo = (z_head_m - T_world_camera[2, 3]) / ray[2]
    return Z_m if abs(Z_m - Z_geo) <= 0.005 else float(Z_geo)


def _normalise(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


def task_pose(spec, p_world: np.ndarray, q_now: np.ndarray | None = None) -> np.ndarray:
    """The task pose `T_world_tcp` for a fastener centroid (the paper's orientation rule)."""
    p = np.asarray(p_world, dtype=float)
    q0 = float(np.clip(p[0] - spec.gantry.origin.position.x, 0.0, spec.gantry.travel_m))
    T_wb = spec.T_world_gantry(q0) @ spec.T_gantry_urbase()
    c = (invert(T_wb) @ np.append(p, 1.0))[:3]
    y = _normalise(np.array([-c[0], -c[1], 0.0]))
    if float(np.linalg.norm(y)) < 0.5:
        y = np.array([0.0, 1.0, 0.0])
    # the rule is stated in the base frame (its z points down here): map it to world
    R_wb = T_wb[:3, :3]
    y_w = _normalise(R_wb @ y)
    y_w[2] = 0.0
    y_w = _normalise(y_w)
    z_w = np.array([0.0, 0.0, -1.0])
    x_w = np.cross(y_w, z_w)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x_w, y_w, z_w, p
    return T


def _yawed(T: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ Rz
    return out


@dataclass
class _Target:
    part_id: str
    p_world: np.ndarray | None
    source: str
    reference_area_px: float | None = None
    reference: tuple | None = None
    removal_profile: object | None = None
    R_view: np.ndarray | None = None
    contacts: list = field(default_factory=list)
    contact_ref: tuple | None = None
    servoed: bool = False
    R_seat: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


class RemovalSkills:
    """The removal skills of a `CellSession` (`session.skills()`)."""

    def __init__(self, session, *, retry: RetryPolicy | None = None) -> None:
        self.session = session
        self.spec = session.spec
        self.cell = session.cell
        self.store = session.store
        self.approach = ApproachParams()
        self.servo_params = ServoParams()
        self.unscrew_params = UnscrewParams()
        self.retry = retry or RetryPolicy()
        self.detector = MetalHeadDetector()
        self._offsets: list[np.ndarray] = []
        self._adaptive = False
        self._servoing = False
        self.servo_reference: ServoReference | None = self._stored_servo_reference()
        """Recorded once per plan on the first seated socket of a servo strategy (and saved)."""
        self.T_world_battery = self.spec.T_world_battery()

    # ---- many ---------------------------------------------------------------------------------
    def remove_many(
        self, part_ids: list[str], strategy: Strategy, *, order: bool = True
    ) -> list[RemovalOutcome]:
        ids = list(dict.fromkeys(part_ids))
        if order and len(ids) > 1:
            ids = self.tsp_order(ids)
        out = []
        for pid in ids:
            self.session.control.checkpoint()
            out.append(self.remove_one(pid, strategy))
        return self.second_pass(out, strategy)

    def second_pass(
        self, outcomes: list[RemovalOutcome], strategy: Strategy
    ) -> list[RemovalOutcome]:
        """`servo_retry`: try once more the fasteners that found nothing to engage before the
        cell's systematic offset was learnt (they were handed over; the store allows the retry)."""
        if strategy != Strategy.SERVO_RETRY or len(self._offsets) < LEARN_MIN:
            return outcomes
        out = list(outcomes)
        for i, o in enumerate(out):
            if o.handed_to_operator and o.signature in (Signature.NO_ENGAGEMENT, Signature.CAM_OUT):
                self.session.control.checkpoint()
                again = self.remove_one(o.part_id, strategy)
                out[i] = RemovalOutcome(again.part_id, again.removed, again.state, again.strategy,
                                        again.signature, o.attempts + again.attempts,
                                        again.evidence, again.reason, again.handed_to_operator,
                                        o.sim_time_s + again.sim_time_s)  # fmt: skip
        return out

    def tsp_order(self, ids: list[str]) -> list[str]:
        """Visit order of `ids` (LKH over their positions from the robot's TCP)."""
        from rapid.sequencing.order import order_tasks

        pts, have, rest = [], [], []
        for pid in ids:
            p = self._estimate(pid)
            if p is None:
                rest.append(pid)
            else:
                pts.append(p)
                have.append(pid)
        if len(have) < 2:
            return have + rest
        depot = self.cell.arm.T_world_tcp()[:3, 3]
        res = order_tasks(np.array(pts), depot, spec=self.spec)
        return [have[i] for i in res.order] + rest

    def _estimate(self, part_id: str) -> np.ndarray | None:
        sp = self.store.part(part_id, self.session.plan_id)
        if sp.pose is None:
            return None
        return (self.T_world_battery @ sp.pose.matrix())[:3, 3]

    # ---- one ----------------------------------------------------------------------------------
    def remove_one(self, part_id: str, strategy: Strategy | str) -> RemovalOutcome:
        """Remove one part with `strategy`; the store records every try and the verdict."""
        strategy = Strategy(strategy)
        store, run = self.store, self.session.run_id
        plan_id = self.session.plan_id
        sp = store.part(part_id, plan_id)
        if sp.state.value == "removed":
            return RemovalOutcome(part_id, True, "removed", strategy.value, Signature.REMOVED,
                                  reason="already removed (confirmed earlier)")  # fmt: skip
        t0 = self.cell.clock.now()
        self._adaptive = strategy == Strategy.SERVO_RETRY
        self._servoing = strategy in (Strategy.SERVO, Strategy.SERVO_RETRY)
        target = self._initial_target(part_id, strategy)
        attempts: list[AttemptRecord] = []
        if target.p_world is None:
            rec = AttemptRecord(strategy.value, Signature.NOT_FOUND, detail=target.notes[-1])
            handed = strategy == Strategy.SERVO_RETRY and self.retry.ask_human
            return self._give_up(part_id, strategy, [rec], t0, handed=handed)
        plan = self._plan_for(strategy)
        for k, step in enumerate(plan):
            self.session.control.checkpoint()
            if k > 0 and attempts and attempts[-1].signature == Signature.STALL:
                step = "repeat"
            store.begin_attempt(part_id, plan_id=plan_id, run_id=run, actor="skill",
                                data={"strategy": strategy.value, "step": step})  # fmt: skip
            try:
                rec, evidence = self._attempt(target, step, k)
            except StopRequested:
                store.record_outcome(part_id, "pending", reason="run stopped mid-attempt",
                                     plan_id=plan_id, run_id=run, actor="skill")  # fmt: skip
                raise
            except (RapidError, DeviceError) as exc:
                rec, evidence = AttemptRecord(step, Signature.NOT_FOUND, detail=str(exc)), None
                self._safe_retract()
            attempts.append(rec)
            if evidence is None and rec.signature == Signature.NO_ENGAGEMENT:
                evidence = self._confirm_gone(target)
                if evidence is not None:
                    attempts[-1] = AttemptRecord(step, Signature.REMOVED, rec.peak_a,
                                                 rec.duration_s, rec.sim_time_s,
                                                 f"{rec.detail}; {evidence.post_check.detail}")  # fmt: skip
            if evidence is not None:
                sp = store.mark_removed(part_id, evidence, plan_id=plan_id, run_id=run,
                                        actor="skill")  # fmt: skip
                return RemovalOutcome(part_id, True, sp.state.value, strategy.value,
                                      Signature.REMOVED, tuple(attempts), evidence,
                                      sim_time_s=self.cell.clock.now() - t0)  # fmt: skip
            last = (
                k == len(plan) - 1
                or (rec.signature == Signature.STALL and k >= 1)
                or rec.detail.startswith("not seen by the scan")
            )
            store.record_outcome(part_id, "failed", reason=f"{rec.signature.value}: {rec.detail}"[:500],
                                 plan_id=plan_id, run_id=run, actor="skill",
                                 data={"signature": rec.signature.value, "strategy": rec.strategy})  # fmt: skip
            if last:
                break
        handed = strategy == Strategy.SERVO_RETRY and self.retry.ask_human
        return self._give_up(part_id, strategy, attempts, t0, handed=handed)

    def _confirm_gone(self, target: _Target) -> Evidence | None:
        """After an attempt whose current said "removed" but whose post-check did not agree, the
        socket found nothing to engage: the socket's contact height (a probe) or a second look
        may now confirm that the head is gone. Evidence: that attempt's current profile and this
        check."""
        prof = target.removal_profile
        if prof is None or len(target.contacts) < 2:
            return None
        (p_head, z_head), (p_now, z_now) = target.contact_ref, target.contacts[-1]
        same_spot = float(np.linalg.norm((p_now - p_head)[:2])) < 0.002
        if same_spot and z_head - z_now >= POST_CHECK_DEPTH_M:
            check = PostCheck(method=SensorKind.PROBE, passed=True, score=1.0,
                              detail=f"the socket came down {1000 * (z_head - z_now):.1f} mm lower "
                              "than on the head, on the same spot: the head is gone")  # fmt: skip
        else:
            gone, score, why = self.post_check(target)
            if not gone:
                return None
            check = PostCheck(method=SensorKind.CAMERA, passed=True, score=score,
                              detail=f"second look: {why}")  # fmt: skip
        return Evidence(sensor=SensorKind.NUTRUNNER_CURRENT, skill="remove_fastener/confirm",
                        current_profile=prof, post_check=check,
                        notes="the removal profile of an earlier attempt, confirmed")  # fmt: skip

    def _plan_for(self, strategy: Strategy) -> list[str]:
        if strategy == Strategy.TAUGHT:
            return ["taught"]
        if strategy == Strategy.VISION:
            return ["vision"]
        if strategy == Strategy.SERVO:
            return ["servo"]
        n = self.retry.max_attempts
        base = ["servo", "reservo"] + [f"spiral{i}" for i in range(len(self.retry.spiral_m))]
        return base[:n]

    def _give_up(self, part_id, strategy, attempts, t0, *, handed: bool) -> RemovalOutcome:
        store, run, plan_id = self.store, self.session.run_id, self.session.plan_id
        sig = attempts[-1].signature if attempts else Signature.NOT_FOUND
        state = store.part(part_id, plan_id).state.value
        if handed:
            store.record_outcome(part_id, "needs_human", plan_id=plan_id, run_id=run, actor="skill",
                                 reason=f"{len(attempts)} attempts failed ({sig.value}); handed to the operator")  # fmt: skip
            state = "needs_human"
        return RemovalOutcome(part_id, False, state, strategy.value, sig, tuple(attempts),
                              reason=attempts[-1].detail if attempts else "",
                              handed_to_operator=handed, sim_time_s=self.cell.clock.now() - t0)  # fmt: skip

    # ---- targets ------------------------------------------------------------------------------
    def _initial_target(self, part_id: str, strategy: Strategy) -> _Target:
        sp = self.store.part(part_id, self.session.plan_id)
        src = sp.part.source
        # a pose from the plan's import is nominal whatever source the template gives it; only a
        # registration in this store (a scan, teaching, an operator) makes it this pack's
        registered = bool(self.store.events(part_id=part_id, kind="part.registered", limit=1))
        if not registered and sp.pose is not None:
            src = PartSource.TEMPLATE
        if strategy == Strategy.TAUGHT:
            if sp.pose is None or src != PartSource.TAUGHT:
                return _Target(part_id, None, src.value, notes=["no taught pose: run rapid teach"])
        elif sp.pose is None or (
            src != PartSource.VISION
            and not (strategy == Strategy.SERVO_RETRY and src == PartSource.TEMPLATE)
        ):
            return _Target(part_id, None, src.value, notes=["not registered by a scan"])
        p = self._estimate(part_id)
        if strategy == Strategy.TAUGHT:
            # replayed as taught: the recorded socket orientation (the part's z is the TCP's -z)
            R = (self.T_world_battery @ sp.pose.matrix())[:3, :3]
            R_tcp = np.column_stack([R[:, 0], -R[:, 1], -R[:, 2]])
            return _Target(part_id, p, src.value, R_seat=R_tcp)
        if src == PartSource.TEMPLATE and p is not None:
            # not seen by the scan: its nominal place, moved by the pack offset the scan measured
            scans = self.store.events(plan_id=self.session.plan_id, kind="skill.scan.done")
            if scans and "offset_m" in scans[-1].data:
                p = p + np.asarray(scans[-1].data["offset_m"], dtype=float)
        return _Target(part_id, p, src.value)

    # ---- one attempt --------------------------------------------------------------------------
    def _attempt(self, target: _Target, step: str, k: int) -> tuple[AttemptRecord, Evidence | None]:
        clock = self.cell.clock
        t0 = clock.now()
        p0 = target.p_world.copy()
        detail = ""
        if step in ("servo", "reservo") and self.cell.roi_camera is not None:
            ok, p_new, why = self.visual_servo(target)
            if not ok:
                if target.source == PartSource.TEMPLATE.value and not target.servoed:
                    # never seen, by the scan nor now: do not attempt a fastener that may not be
                    # there (an attempt at nothing); the operator is asked to check
                    return AttemptRecord(step, Signature.NOT_FOUND, sim_time_s=clock.now() - t0,
                                         detail=f"not seen by the scan nor the servo ({why})"), None  # fmt: skip
                if step == "servo" and not target.servoed:
                    detail = f"servo: {why}; approach from the scan's estimate"
                else:
                    return AttemptRecord(step, Signature.NOT_FOUND, sim_time_s=clock.now() - t0,
                                         detail=f"servo: {why}"), None  # fmt: skip
            else:
                target.p_world = p_new
                target.servoed = True
        p = target.p_world.copy()
        learned = self._learned_offset(target) if self._adaptive and target.servoed else None
        if learned is not None:
            p = p + learned
        if step.startswith("spiral"):
            i = int(step[6:])
            r = self.retry.spiral_m[i]
            ang = 2 * math.pi * (i % 3) / 3 + (math.pi / 3 if i >= 3 else 0.0)
            p = p + r * np.array([math.cos(ang), math.sin(ang), 0.0])
        if target.R_seat is not None:  # the servo view's (or the taught) orientation
            T_task = np.eye(4)
            T_task[:3, :3], T_task[:3, 3] = target.R_seat, p
        else:
            T_task = task_pose(self.spec, p)
        if target.reference is None:
            self.pre_check(target)
        rec = self._unscrew_at(target, T_task, step)
        if self._adaptive and target.servoed and rec[1] is not None and target.R_view is not None:
            off = target.R_view.T @ (p - target.p_world)  # in the servo view's tool frame
            self._offsets.append(off[:2].copy())
        moved = float(np.linalg.norm((p - p0)[:2]))
        rec = AttemptRecord(rec[0].strategy, rec[0].signature, rec[0].peak_a, rec[0].duration_s,
                            clock.now() - t0, (detail + " " + rec[0].detail).strip(), moved), rec[1]  # fmt: skip
        return rec

    def _learned_offset(self, target: _Target) -> np.ndarray | None:
        """The cell's systematic servo error learnt from evidence (`servo_retry` only): the
        median of the offsets at which earlier fasteners of this session seated, in the servo
        view's tool frame (a hand-eye error is fixed there), once `LEARN_MIN` have seated."""
        if len(self._offsets) < LEARN_MIN or target.R_view is None:
            return None
        o = np.median(np.array(self._offsets), axis=0)
        return target.R_view @ np.array([o[0], o[1], 0.0])

    def _solve_task(self, T_task: np.ndarray, lift_m: float) -> tuple[np.ndarray, np.ndarray]:
        """A reachable yaw of the task pose lifted by `lift_m`: (T, q)."""
        err: Exception | None = None
        for yaw in (0.0, math.pi, math.pi / 2, -math.pi / 2):
            T = _yawed(T_task, yaw)
            T[:3, 3] = T_task[:3, 3] - lift_m * T[:3, 2]
            try:
                return T, self.cell.solve(T)
            except (KinematicsError, WorkspaceViolation) as exc:
                err = exc
        raise err  # type: ignore[misc]

    def _unscrew_at(self, target: _Target, T_task: np.ndarray, step: str):
        a, cell, arm, nut = self.approach, self.cell, self.cell.arm, self.cell.nutrunner
        T_hover, q_hover = self._solve_task(T_task, a.hover_m)
        cell.move_to_joints(q_hover)
        T_above = T_hover.copy()
        T_above[:3, 3] = T_hover[:3, 3] + (a.hover_m - a.above_m) * T_hover[:3, 2]
        cell.move_linear(T_above, a.approach_speed_m_s)
        self.session.control.checkpoint()
        t_arm = getattr(arm, "motion_time_s", None)
        arm.start_force_mode(self.spec.safety.contact_force_n)
        if t_arm is not None:
            cell.clock.add(arm.motion_time_s - t_arm, "motion")
        T_contact = arm.T_world_tcp()
        target.contacts.append((T_contact[:3, 3].copy(), float(T_contact[2, 3])))
        nut.clear_current()
        p = self.unscrew_params
        verdict = None
        want_reference = self._wants_reference()
        try:
            nut.run(Direction.loosen(), duty=p.duty)
            t_start = None
            while True:
                cell.wait(p.chunk_s, "unscrew")
                status = nut.status()
                trace = nut.current()
                if len(trace) == 0:
                    continue
                if t_start is None:  # the stream's clock: its first sample after the start
                    t_start = float(trace.t_s[0])
                if want_reference and status.fault is None and _seated(trace, t_start, p):
                    want_reference = False
                    nut.stop()
                    self.record_servo_reference(target.part_id)  # back on the seat, pushing
                    # the same routine goes on: the fastener broke away while the socket seated,
                    # so the run-out now follows in the same current trace (one profile)
                    nut.run(Direction.loosen(), duty=p.duty)
                    continue
                verdict = judge_current(trace, t_start, p, fault=status.fault)
                if verdict.done:
                    break
        finally:
            try:
                nut.stop()
            finally:
                arm.stop_force_mode()
        if nut.status().fault:
            reset = getattr(nut, "reset", None)
            if reset is not None:
                reset()
        T_up = arm.T_world_tcp()
        T_up[:3, 3] -= a.hover_m * T_up[:3, 2]
        cell.move_linear(T_up, a.retract_speed_m_s)
        prof = verdict.profile
        sig = verdict.signature
        detail = f"loaded {verdict.loaded_s:.2f} s, peak {prof.peak_a:.1f} A"
        rec = AttemptRecord(step, sig, prof.peak_a, prof.duration_s, detail=detail)
        if sig != Signature.REMOVED:
            return rec, None
        gone, score, why = self.post_check(target)
        if not gone:
            target.removal_profile = prof
            target.contact_ref = target.contacts[-1]
            return AttemptRecord(step, Signature.STILL_THERE, prof.peak_a, prof.duration_s,
                                 detail=f"{detail}; post-check: {why}"), None  # fmt: skip
        ev = Evidence(
            sensor=SensorKind.NUTRUNNER_CURRENT,
            skill=f"remove_fastener/{step}",
            current_profile=prof,
            post_check=PostCheck(method=SensorKind.CAMERA, passed=True, score=score, detail=why),
            notes=detail,
        )
        return rec, ev

    # ---- the servo's reference image ------------------------------------------------------------
    def _wants_reference(self) -> bool:
        sp = self.servo_params
        return (
            self._servoing
            and sp.use_reference
            and self.servo_reference is None
            and self.cell.roi_camera is not None
            and hasattr(self.cell.arm, "comply_laterally")
        )

    def seat_to_view(self) -> np.ndarray:
        """`T_seat_view`: the TCP of the servo view relative to the TCP of a seat (tool frame; no
        rotation): the nominal hand-eye transform's camera looks along its optical axis at the
        seat point from the standoff. A fixed offset: only its constancy matters."""
        T_tcp_cam = invert(self.spec.T_tool0_tcp()) @ self.spec.T_tool0_camera()
        T_seat_cam = np.eye(4)
        T_seat_cam[:3, :3] = T_tcp_cam[:3, :3]
        T_seat_cam[:3, 3] = -T_tcp_cam[:3, 2] * self.servo_params.standoff_m
        return T_seat_cam @ invert(T_tcp_cam)

    def _stored_servo_reference(self) -> ServoReference | None:
        """The plan's latest saved reference, or None (none saved, or one that does not parse:
        then a new one is recorded)."""
        try:
            plan_id = self.session._pid()
        except RapidError:
            return None
        events = self.store.events(plan_id=plan_id, kind=SERVO_REFERENCE_EVENT)
        if not events:
            return None
        d = events[-1].data
        try:
            h = np.asarray(d["h_camera"], dtype=float)
            T = np.asarray(d["T_world_seat"], dtype=float)
            ref = ServoReference(h, str(d["part_id"]), T, float(d.get("lateral_m", 0.0)))
        except (KeyError, TypeError, ValueError):
            return None
        ok = h.shape == (3,) and T.shape == (4, 4) and np.isfinite(h).all() and h[2] > 0
        return ref if ok and np.isfinite(T).all() else None

    def _save_servo_reference(self, ref: ServoReference) -> None:
        self.store.append_event(
            SERVO_REFERENCE_EVENT,
            {
                "part_id": ref.part_id,
                "h_camera": ref.h_camera.tolist(),
                "T_world_seat": ref.T_world_seat.tolist(),
                "lateral_m": ref.lateral_m,
            },
            plan_id=self.session._pid(),
            run_id=self.session.run_id,
            part_id=ref.part_id,
            actor="skills",
        )

    def record_servo_reference(self, part_id: str) -> ServoReference | None:
        """With the socket seated in force mode: centre on the axis (lateral compliance), note
        the seat, lift off, look from the seat's view pose and record where the head is
        (`ServoReference`); then come back onto the same seat, in force mode again. Returns the
        reference (None when it could not be recorded; the socket is back on the seat anyway)."""
        cell, arm, a = self.cell, self.cell.arm, self.approach
        lateral = float(arm.comply_laterally())
        T_seat = arm.T_world_tcp()
        arm.stop_force_mode()
        ref = None
        try:
            T_off = T_seat.copy()
            T_off[:3, 3] -= a.above_m * T_seat[:3, 2]
            cell.move_linear(T_off, a.retract_speed_m_s)
            q_view = cell.solve(T_seat @ self.seat_to_view(), closest=False)
            cell.move_to_joints(q_view)
            found, frame = self._look()
            if found is not None:
                det, u, v = found
                Z = self._head_depth(frame, det, u, v)
                if Z is not None:
                    K = frame.intrinsics
                    x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy
                    Z = _plausible_depth(Z, frame.T_world_camera, x, y, float(T_seat[2, 3]))
                    ref = ServoReference(np.array([x * Z, y * Z, Z]), part_id, T_seat, lateral)
                    self.servo_reference = ref
                    self._save_servo_reference(ref)
        except (KinematicsError, WorkspaceViolation):
            ref = None
        T_hover, q_hover = self._solve_task(T_seat, a.hover_m)
        cell.move_to_joints(q_hover)
        T_above = T_seat.copy()
        T_above[:3, 3] -= a.above_m * T_seat[:3, 2]
        cell.move_linear(T_above, a.approach_speed_m_s)
        t_arm = getattr(arm, "motion_time_s", None)
        arm.start_force_mode(self.spec.safety.contact_force_n)
        if t_arm is not None:
            cell.clock.add(arm.motion_time_s - t_arm, "motion")
        return ref

    @staticmethod
    def _head_depth(frame, det, u: float, v: float) -> float | None:
        """Median depth over the central half of the box (the head, not the cover around it)."""
        bx = det.box_xyxy
        cu, cv, hw, hh = u + 0.5, v + 0.5, (bx[2] - bx[0]) / 4, (bx[3] - bx[1]) / 4
        b = np.array([cu - hw, cv - hh, cu + hw + 1, cv + hh + 1]).astype(int)
        patch = frame.depth_m[max(b[1], 0) : b[3], max(b[0], 0) : b[2]]
        z = patch[patch > 0]
        return float(np.median(z)) if z.size >= 3 else None

    def _safe_retract(self) -> None:
        try:
            arm = self.cell.arm
            if getattr(arm, "in_force_mode", False):
                arm.stop_force_mode()
            self.cell.nutrunner.stop()
            T = arm.T_world_tcp()
            T[:3, 3] -= self.approach.hover_m * T[:3, 2]
            self.cell.move_linear(T, self.approach.retract_speed_m_s)
        except (RapidError, DeviceError):
            pass

    # ---- vision -------------------------------------------------------------------------------
    def _camera_view_pose(
        self, p_world: np.ndarray, first: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose that puts the camera's optical axis through `p_world` at the standoff (the
        IK's best-ranked configuration, which keeps the arm out of the camera's view)."""
        T_seat_view = self.seat_to_view()
        T_task = task_pose(self.spec, p_world)
        err: Exception | None = None
        yaws = (0.0, math.pi, math.pi / 2, -math.pi / 2)
        for yaw in yaws[first:] + yaws[:first]:
            T_wt = _yawed(T_task, yaw) @ T_seat_view
            try:
                return T_wt, self.cell.solve(T_wt, closest=False)
            except (KinematicsError, WorkspaceViolation) as exc:
                err = exc
        raise err  # type: ignore[misc]

    def _look(self, gate_px: float | None = None):
        """Capture the ROI camera; the detection nearest the optical axis (or None) and the frame."""
        cam = self.cell.roi_camera
        frame = cam.capture()
        self.cell.clock.add(self.servo_params.frame_s, "camera")
        K = frame.intrinsics
        dets = self.detector.detect(frame.color)
        gate = self.servo_params.gate_px if gate_px is None else gate_px
        best, best_d = None, math.inf
        for d in dets:
            u = 0.5 * (d.box_xyxy[0] + d.box_xyxy[2]) - 0.5
            v = 0.5 * (d.box_xyxy[1] + d.box_xyxy[3]) - 0.5
            dist = math.hypot(u - K.cx, v - K.cy)
            if dist < gate and dist < best_d:
                best, best_d = (d, u, v), dist
        return best, frame

    @staticmethod
    def _occluded(frame) -> bool:
        """Something near the camera fills the view (the arm itself): no view of the cover."""
        d = frame.depth_m[frame.depth_m > 0]
        return d.size < 0.5 * frame.depth_m.size or float(np.median(d)) < 0.6 * 0.30

    @staticmethod
    def _area(det) -> float:
        b = det.box_xyxy
        return float((b[2] - b[0]) * (b[3] - b[1]))

    def visual_servo(self, target: _Target) -> tuple[bool, np.ndarray | None, str]:
        """Translation-only IBVS onto the target (the paper's law): returns (converged, the
        refined head position in `world`, why not)."""
        sp = self.servo_params
        cell = self.cell
        ref = self.servo_reference if sp.use_reference else None
        s_star = np.zeros(2) if ref is None else ref.s_star
        z_head = float(target.p_world[2])
        _, q = self._camera_view_pose(target.p_world)
        cell.move_to_joints(q)
        for it in range(sp.max_iterations):
            self.session.control.checkpoint()
            found, frame = self._look()
            if found is None and it == 0:  # occluded or out of view: look from the other side
                _, q = self._camera_view_pose(target.p_world, first=1)
                cell.move_to_joints(q)
                found, frame = self._look()
            if found is None:
                return False, None, f"target lost at iteration {it}"
            det, u, v = found
            K = frame.intrinsics
            x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy
            Z = self._head_depth(frame, det, u, v)
            if Z is None:
                return False, None, "no depth on the target"
            e = np.array([x, y]) - s_star
            T_wc = frame.T_world_camera
            T_tcp = cell.arm.T_world_tcp()
            if ref is None:
                # the head's position: the ray through the feature meets the head's height from
                # the scan (depth only sets the interaction matrix; a stray depth cannot move it)
                ray = T_wc[:3, :3] @ np.array([x, y, 1.0])
                t_hit = (z_head - T_wc[2, 3]) / ray[2] if abs(ray[2]) > 1e-6 else Z
                p_head = T_wc[:3, 3] + ray * t_hit
            else:
                # the seat: the view that would put the head where the reference saw it, moved
                # back by the seat-to-view offset (the camera translates by h - h*). The head's
                # depth is the measured one unless a stray depth (the cover's edge, a hole in
                # the box) puts it off the head's height from the scan by more than 5 mm
                Z_head = _plausible_depth(Z, T_wc, x, y, z_head)
                T_v = T_tcp.copy()
                T_v[:3, 3] += T_wc[:3, :3] @ (Z_head * np.array([x, y, 1.0]) - ref.h_camera)
                p_head = (T_v @ invert(self.seat_to_view()))[:3, 3]
            target.reference_area_px = self._area(det) * (Z / sp.standoff_m) ** 2
            # the view is the post-check's reference (the same configuration later): the head
            # as first seen, never its empty seat
            if target.reference is None or not target.servoed:
                z_top = float((invert(T_wc) @ np.append(p_head, 1.0))[2])
                q_view = cell.arm.joint_positions()
                ring = self._ring_depth(frame, u, v, z_top)
                # a view whose ring the sensor's ghosts spoilt does not replace a usable one
                if ring is not None or target.reference is None or target.reference[2] is None:
                    target.reference = (u, v, ring, z_top, q_view)
            target.R_view = T_tcp[:3, :3]
            target.R_seat = T_tcp[:3, :3].copy()  # the approach keeps the view's orientation
            if float(np.linalg.norm(e)) * K.fx <= sp.tol_px:
                return True, p_head, ""
            L = np.array([[-1.0 / Z, 0.0, x / Z], [0.0, -1.0 / Z, y / Z]])
            v_cam = -sp.gain * (np.linalg.pinv(L) @ e)
            T = cell.arm.T_world_tcp()
            T[:3, 3] += T_wc[:3, :3] @ v_cam
            cell.move_linear(T, 0.1)
        return True, p_head, "iteration cap"

    def _view(self, target: _Target, q: np.ndarray | None = None):
        """Move the camera over the target's estimate (or to the configuration `q` of an earlier
        view) and capture; returns (detection near the axis or None, frame, q)."""
        if q is not None:
            self.cell.move_to_joints(q)
            found, frame = self._look(gate_px=25.0)
            return found, frame, q
        _, q = self._camera_view_pose(target.p_world)
        self.cell.move_to_joints(q)
        found, frame = self._look(gate_px=25.0)
        if found is None and self._occluded(frame):
            _, q = self._camera_view_pose(target.p_world, first=1)
            self.cell.move_to_joints(q)
            found, frame = self._look(gate_px=25.0)
        return found, frame, q

    def _ring_depth(self, frame, u: float, v: float, z_m: float) -> float | None:
        K = frame.intrinsics
        px_per_m = K.fx / max(z_m, 1e-3)
        vv, uu = np.mgrid[0 : K.height, 0 : K.width]
        d = np.hypot(uu - u, vv - v) / px_per_m
        ring = (d >= POST_CHECK_RING_M[0]) & (d <= POST_CHECK_RING_M[1]) & (frame.depth_m > 0)
        vals = frame.depth_m[ring]
        # the sensor's ghosts and flying pixels on metal lie centimetres off: keep a band
        vals = vals[np.abs(vals - z_m) < 0.015]
        if vals.size < 5:
            return None
        return float(np.median(vals))

    def pre_check(self, target: _Target) -> None:
        """The reference view for the post-check: where the head is and its ring's depth."""
        if self.cell.roi_camera is None:
            return
        try:
            found, frame, q = self._view(target)
        except (KinematicsError, WorkspaceViolation):
            return
        if found is None:
            target.reference = None
            return
        _, u, v = found
        z_top = float((invert(frame.T_world_camera) @ np.append(target.p_world, 1.0))[2])
        target.reference = (u, v, self._ring_depth(frame, u, v, z_top), z_top, q)

    def post_check(self, target: _Target) -> tuple[bool, float, str]:
        """Look again from the reference view: the head is gone when no head is seen near the
        axis, or when the ring around the axis (`POST_CHECK_RING_M`) now lies at least
        `POST_CHECK_DEPTH_M` deeper than in the reference view (the head's top became its seat)."""
        if self.cell.roi_camera is None:
            return True, 0.0, "no camera: current profile only"
        ref = target.reference
        try:
            found, frame, _ = self._view(target, None if ref is None else ref[4])
        except (KinematicsError, WorkspaceViolation) as exc:
            return False, 0.0, f"cannot look: {exc}"
        if found is None:
            return True, 1.0, "no fastener head in view where it was"
        if ref is None or ref[2] is None:
            return False, 0.0, "a head is in view and there is no reference view to compare"
        u, v, z_before, z_top, _ = ref
        z_after = self._ring_depth(frame, u, v, z_top)
        if z_after is None:
            return False, 0.0, "no depth where the head was"
        deeper = z_after - z_before
        if deeper >= POST_CHECK_DEPTH_M:
            return (
                True,
                float(min(1.0, deeper / (2 * POST_CHECK_DEPTH_M))),
                (
                    f"where the head was the surface is {1000 * deeper:.1f} mm deeper: only its seat "
                    "is left"
                ),
            )
        return False, 0.0, f"the head is still there ({1000 * deeper:+.1f} mm)"
