"""`rapid run --dry-run`: connect, read every device, plan every motion of the job, move nothing.

The plan is what the job would command, in its order: the scan's views (when the strategy needs
vision), then per robot step the fasteners in their visit order (the same TSP as the job), each with
its transfer to the hover pose above the head (in the cell's motion mode: planned, the hover whose
line down to the head is free and the checked transfer there; direct, the closed-form IK nearest
the previous configuration and a synchronised joint move within the spec's limits), the straight approach,
the force-mode descent, the unscrewing (an estimate from the fastener's thread) and the retract.
Nothing is skipped in silence: a target outside the envelope or without a joint solution is listed
as refused with its reason, a part without a pose as missing (the job's scan would find it), a
human step as the operator's, a hazardous step as waiting for an operator confirmation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import DeviceError, KinematicsError, PlanningError, WorkspaceViolation
from rapid.plan.models import Actor, Plan

__all__ = ["JobPlan", "PlannedStep", "Refusal", "plan_job", "print_plan", "unscrew_estimate_s"]

VISION_STRATEGIES = ("vision", "servo", "servo_retry")
_PITCH_M = {"M5": 0.0008, "M6": 0.001, "M8": 0.00125, "M10": 0.0015, "M12": 0.00175, "M14": 0.002}
_DEFAULT_THREAD_LENGTH_M = 0.012
_LOADED_SPEED = 0.8  # the loosening duty's share of the no-load speed (the motor model's regime)


@dataclass(frozen=True)
class Refusal:
    """A motion the job could not make: what it was for and why (the planner's own words)."""

    what: str
    part_id: str | None
    reason: str


@dataclass
class PlannedStep:
    """One step of the job as planned: its fasteners, motions and times [s]."""

    id: str
    name: str
    actor: str
    parts: int = 0
    planned: int = 0
    motion_s: float = 0.0
    unscrew_s: float = 0.0
    note: str = ""

    @property
    def total_s(self) -> float:
        return self.motion_s + self.unscrew_s


@dataclass
class JobPlan:
    """The dry run's result."""

    devices: list[tuple[str, str]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    scan_views: int = 0
    scan_s: float = 0.0
    steps: list[PlannedStep] = field(default_factory=list)
    refused: list[Refusal] = field(default_factory=list)
    missing_poses: list[str] = field(default_factory=list)
    motions: int = 0

    @property
    def total_s(self) -> float:
        return self.scan_s + sum(s.total_s for s in self.steps)


def unscrew_estimate_s(spec: CellSpec, part) -> float:
    """Time to back the fastener's thread out at the tool's loaded speed [s] (an estimate)."""
    f = part.fastener
    thread = f.thread.value if f is not None and f.thread is not None else "M6"
    length = (f.thread_length_m if f is not None else None) or _DEFAULT_THREAD_LENGTH_M
    turns = length / _PITCH_M.get(thread, 0.001)
    return turns / (spec.tool.max_rpm * _LOADED_SPEED / 60.0)


def _read_devices(spec: CellSpec, cell, job: JobPlan) -> np.ndarray:
    q = cell.arm.joint_positions()
    T = cell.arm.T_world_tcp()
    job.devices.append(
        (
            "arm",
            f"{cell.arm.name}: q = {np.round(q, 4).tolist()}, TCP {np.round(T[:3, 3], 3).tolist()} m",
        )
    )
    if not spec.within_limits(q):
        job.problems.append("arm: the measured joints are outside the spec's joint limits")
    why = spec.workspace.violation(T[:3, 3])
    if why is not None:
        job.problems.append(f"arm: the TCP is outside the workspace envelope now: {why}")
    st = cell.nutrunner.status()
    job.devices.append(
        (
            "nut-runner",
            f"{cell.nutrunner.name}: enabled {st.enabled}, running {st.running}, "
            f"fault {st.fault or 'none'}",
        )
    )
    if st.fault:
        job.problems.append(f"nut-runner: fault {st.fault} latched (reset it before the run)")
    if st.running:
        job.problems.append("nut-runner: the motor is running")
    if cell.gantry is not None:
        g = cell.gantry.status()
        job.devices.append(
            (
                "gantry",
                f"{cell.gantry.name}: position {g.position_m:.4f} m, homed {g.homed}, "
                f"moving {g.moving}, fault {g.fault or 'none'}",
            )
        )
        if abs(g.position_m - float(q[0])) > 1e-3:
            job.problems.append(
                f"gantry: encoder {g.position_m:.4f} m but the arm's joint 0 reads {q[0]:.4f} m"
            )
        if g.fault:
            job.problems.append(f"gantry: fault {g.fault}")
        if not g.homed:
            job.problems.append("gantry: not homed since power-up (home it before the run)")
    if cell.camera is not None:
        K, want = cell.camera.intrinsics, spec.camera.intrinsics
        job.devices.append(("camera", f"{cell.camera.name}: {K.width} x {K.height} px"))
        if (K.width, K.height) != (want.width, want.height):
            job.problems.append(
                f"camera: {K.width} x {K.height} px but the spec says {want.width} x {want.height}"
            )
    return q


def _transfer(spec: CellSpec, q_from: np.ndarray, q_to: np.ndarray) -> float:
    from rapid.skills.cell import joint_move

    return joint_move(spec, q_from, q_to).duration_s


def plan_job(
    spec: CellSpec,
    plan: Plan,
    cell,
    *,
    steps: list[str],
    strategy: str,
    skip: set[str] | frozenset[str] = frozenset(),
) -> JobPlan:
    """Plan the job's motions on `cell` from its measured state; moves nothing (see the module)."""
    from rapid.sequencing.order import order_tasks
    from rapid.skills.removal import ApproachParams, task_pose
    from rapid.skills.removal.poses import solve_task

    job = JobPlan()
    q = _read_devices(spec, cell, job)
    approach = ApproachParams()
    T_wb = spec.T_world_battery()
    chosen = [st for st in plan.steps if st.id in steps]
    vision = strategy in VISION_STRATEGIES
    if vision and any(st.actor == Actor.ROBOT for st in chosen):
        q = _plan_scan(spec, q, job)
    for st in chosen:
        todo = [p for p in st.parts if p.id not in skip and p.state.value != "removed"]
        ps = PlannedStep(st.id, st.name, st.actor.value, parts=len(todo))
        job.steps.append(ps)
        if st.actor == Actor.HUMAN:
            ps.note = "operator's step: the robot does not act"
            continue
        if st.hazards:
            ps.note = (
                f"hazards {', '.join(h.value for h in st.hazards)}: the robot acts only after an "
                "operator confirmation of this step"
            )
        fasteners = [p for p in todo if p.is_fastener]
        posed = [p for p in fasteners if p.pose is not None]
        job.missing_poses += [p.id for p in fasteners if p.pose is None]
        if not posed:
            continue
        pts = np.array([(T_wb @ p.pose.matrix())[:3, 3] for p in posed])
        depot = cell.arm.T_world_tcp()[:3, 3]
        order = order_tasks(pts, depot, spec=spec).order if len(posed) > 1 else [0]
        for i in order:
            part, p_world = posed[int(i)], pts[int(i)]
            T_task = task_pose(spec, p_world, q)
            try:
                # as the removal skills choose it (a reachable yaw; in planned mode a hover whose
                # line down to the head is free, reached by the planned, checked transfer)
                _, q_hover = solve_task(cell, T_task, approach.hover_m)
                if cell.motion_mode == "planned":
                    t_move = cell.motion().plan(q, q_hover).duration_s
                else:
                    t_move = _transfer(spec, q, q_hover)
            except (WorkspaceViolation, KinematicsError, PlanningError, DeviceError) as exc:
                job.refused.append(Refusal(f"transfer to {part.id}", part.id, str(exc)))
                continue
            line = approach.hover_m - approach.above_m
            t_lines = (
                line / approach.approach_speed_m_s + approach.hover_m / approach.retract_speed_m_s
            )
            t_descent = approach.above_m / 0.01
            ps.planned += 1
            ps.motion_s += t_move + t_lines + t_descent
            ps.unscrew_s += unscrew_estimate_s(spec, part)
            job.motions += 4  # transfer, approach line, force-mode descent, retract line
            q = q_hover
    return job


def _plan_scan(spec: CellSpec, q: np.ndarray, job: JobPlan) -> np.ndarray:
    from rapid.perception.scan import plan_scan_path, scan_camera_poses

    poses = scan_camera_poses(spec)
    views, skipped = plan_scan_path(spec, poses, q)
    for k in range(skipped):
        job.refused.append(
            Refusal(f"scan view {k + 1} of {skipped} skipped", None, "no joint solution")
        )
    frame_s = 1.0 / 30.0
    for v in views:
        job.scan_s += _transfer(spec, q, v.q) + frame_s
        q = v.q
        job.motions += 1
    job.scan_views = len(views)
    return q


def print_plan(con, job: JobPlan) -> None:
    """The dry run's report on the terminal."""
    from rich.table import Table

    con.print("dry run: nothing moves, nothing is written")
    for name, text in job.devices:
        con.print(f"  {name:>10}  {text}")
    for p in job.problems:
        con.print(f"  [red]problem[/red]: {p}")
    table = Table(title="the job as planned (simulated cell time)")
    for col in ("step", "actor", "parts", "planned", "motion s", "unscrew s (est.)", "total min"):
        table.add_column(col)
    if job.scan_views:
        scan = ("scan", "robot", "-", f"{job.scan_views} views", f"{job.scan_s:.1f}", "-")
        table.add_row(*scan, f"{job.scan_s / 60:.1f}")
    for s in job.steps:
        table.add_row(
            s.id,
            s.actor,
            str(s.parts),
            str(s.planned),
            f"{s.motion_s:.1f}",
            f"{s.unscrew_s:.1f}",
            f"{s.total_s / 60:.1f}",
        )
    con.print(table)
    for s in job.steps:
        if s.note:
            con.print(f"  {s.id}: {s.note}", soft_wrap=True)
    con.print(
        f"  {job.motions} motions planned, {job.total_s / 60:.1f} min of cell time without retries"
    )
    if job.refused:
        con.print(f"  [red]{len(job.refused)} refused[/red]:")
        for r in job.refused:
            con.print(f"    {r.what}: {r.reason}", soft_wrap=True)
    if job.missing_poses:
        shown = ", ".join(job.missing_poses[:10]) + (" ..." if len(job.missing_poses) > 10 else "")
        missing = (
            f"  {len(job.missing_poses)} part(s) without a pose (the scan finds them): {shown}"
        )
        con.print(missing, soft_wrap=True)
