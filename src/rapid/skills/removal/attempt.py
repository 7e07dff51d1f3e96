"""One attempt at one fastener: the task pose for the step, the unscrew routine, the verdict.

The pose: the target's estimate, servoed first for a servo step (`servo.visual_servo`), moved by
the learnt offset (`servo_retry`), by the step's spiral offset; the orientation is the servo view's
(or the taught one), else the paper's rule (`poses.task_pose`). Then a joint move to the hover pose
5 cm above, and the force-mode unscrew routine (`rapid.skills.unscrew.unscrew`) from 1 cm above;
when it says removed, the post-check must agree before there is evidence (looking first from the
next fastener's view, where the arm goes next anyway). Frames: `world`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rapid.plan.models import PartSource
from rapid.skills.removal.plans import AttemptStep, StepKind
from rapid.skills.removal.poses import solve_task, task_pose
from rapid.skills.removal.reference import record_servo_reference
from rapid.skills.removal.servo import visual_servo
from rapid.skills.removal.target import Contact, Target
from rapid.skills.removal.verify import post_check, pre_check
from rapid.skills.results import AttemptReason, AttemptRecord, Signature
from rapid.skills.unscrew import unscrew
from rapid.store.evidence import Evidence, PostCheck, SensorKind

if TYPE_CHECKING:
    from rapid.skills.removal.orchestrator import RemovalSkills

__all__ = ["run_attempt"]


def run_attempt(
    skills: RemovalSkills, target: Target, step: AttemptStep
) -> tuple[AttemptRecord, Evidence | None]:
    """Try `step` on `target`: the record and, when the removal is confirmed, its evidence."""
    clock = skills.cell.clock
    t0 = clock.now()
    p0 = target.p_world.copy()
    detail = ""
    if step.servos and skills.eye.available:
        res = visual_servo(
            skills.cell,
            skills.eye,
            skills.servo_params,
            skills.servo_reference,
            target,
            skills.checkpoint,
        )
        why = res.why
        converged = res.converged
        if converged:
            other = skills.other_head_nearer(target.part_id, res.p_head, p0)
            if other is not None:  # locked onto a neighbour: its removal is not this one's
                converged = False
                why = (
                    f"converged {1000 * other[1]:.0f} mm from {other[0]}, nearer it than this "
                    "fastener's estimate"
                )
        if not converged:
            if target.source == PartSource.TEMPLATE.value and not target.servoed:
                # never seen, by the scan nor now: do not attempt a fastener that may not be
                # there (an attempt at nothing); the operator is asked to check
                return AttemptRecord(
                    str(step),
                    Signature.NOT_FOUND,
                    sim_time_s=clock.now() - t0,
                    detail=f"not seen by the scan nor the servo ({why})",
                    reason=AttemptReason.NOT_SEEN,
                ), None
            if step.kind == StepKind.SERVO and not target.servoed:
                detail = f"servo: {why}; approach from the scan's estimate"
            else:
                return AttemptRecord(
                    str(step),
                    Signature.NOT_FOUND,
                    sim_time_s=clock.now() - t0,
                    detail=f"servo: {why}",
                    reason=AttemptReason.SERVO_LOST,
                ), None
        else:
            target.p_world = res.p_head
            target.servoed = True
            _keep_wide_reference(skills, target)  # the camera over the head in place
    p = target.p_world.copy()
    learning = skills.adaptive and target.servoed
    learned = skills.learner.offset(target.R_view) if learning else None
    if learned is not None:
        p = p + learned
    spiral = step.spiral_offset(skills.retry)
    if spiral is not None:
        p = p + spiral
    if target.R_seat is not None:  # the servo view's (or the taught) orientation
        T_task = np.eye(4)
        T_task[:3, :3], T_task[:3, 3] = target.R_seat, p
    else:
        T_task = task_pose(skills.spec, p)
    if target.reference is None:
        pre_check(skills.eye, target)
        _keep_wide_reference(skills, target)
    rec, evidence = _unscrew_at(skills, target, T_task, step)
    if learning and evidence is not None and target.R_view is not None:
        skills.learner.record(target.R_view, p, target.p_world)
    moved = float(np.linalg.norm((p - p0)[:2]))
    return AttemptRecord(
        rec.strategy,
        rec.signature,
        rec.peak_a,
        rec.duration_s,
        clock.now() - t0,
        (detail + " " + rec.detail).strip(),
        moved,
    ), evidence


def _keep_wide_reference(skills: RemovalSkills, target: Target) -> None:
    """With a next fastener to look from, the head in place as the camera's last look at it saw
    it, once (`verify.seen_gone_from`)."""
    ref = target.reference
    if ref is None or ref.p_top_world is None or target.wide is not None:
        return
    if skills.looks_ahead:
        target.wide = skills.eye.wide_reference(ref.p_top_world)


def _unscrew_at(
    skills: RemovalSkills, target: Target, T_task: np.ndarray, step: AttemptStep
) -> tuple[AttemptRecord, Evidence | None]:
    a, cell = skills.approach, skills.cell
    T_hover, q_hover = solve_task(cell, T_task, a.hover_m)
    cell.move_to_joints(q_hover, label="hover")
    T_above = T_hover.copy()
    T_above[:3, 3] = T_hover[:3, 3] + (a.hover_m - a.above_m) * T_hover[:3, 2]
    on_seated = None
    if skills.wants_reference():

        def on_seated() -> None:
            record_servo_reference(
                cell,
                skills.eye,
                a,
                target.part_id,
                on_recorded=skills.keep_servo_reference,
                unscrew_params=skills.unscrew_params,
            )

    result = unscrew(
        cell,
        T_above,
        params=skills.unscrew_params,
        force_n=skills.spec.safety.contact_force_n,
        approach_speed_m_s=a.approach_speed_m_s,
        descent_speed_m_s=a.descent_speed_m_s,
        retract_m=a.hover_m,
        retract_speed_m_s=a.retract_speed_m_s,
        T_retract=T_hover,
        checkpoint=skills.checkpoint,
        on_seated=on_seated,
    )
    if result.T_world_contact is not None:
        T_c = result.T_world_contact
        target.contacts.append(Contact(T_c[:3, 3].copy(), float(T_c[2, 3])))
    sig, detail = result.signature, result.detail
    rec = AttemptRecord(str(step), sig, result.peak_a, result.duration_s, detail=detail)
    if sig != Signature.REMOVED:
        return rec, None
    check = post_check(skills.eye, target, loaded_s=result.loaded_s, q_ahead=skills.view_ahead())
    if not check.gone:
        target.removal_profile = result.profile
        target.contact_ref = target.contacts[-1]
        return AttemptRecord(
            str(step),
            Signature.STILL_THERE,
            result.peak_a,
            result.duration_s,
            detail=f"{detail}; post-check: {check.detail}",
        ), None
    ev = Evidence(
        sensor=SensorKind.NUTRUNNER_CURRENT,
        skill=f"remove_fastener/{step}",
        current_profile=result.profile,
        post_check=PostCheck(
            method=SensorKind.CAMERA, passed=True, score=check.score, detail=check.detail
        ),
        notes=detail,
    )
    return rec, ev
