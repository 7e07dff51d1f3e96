"""Verification: the reference view before an attempt, the post-check after it, a second confirmation.

The post-check looks again from the reference view: the head is gone when no head is seen near the
axis where the reference view saw one (a head the detector never saw proves nothing by its absence:
then only a full run-out of the current counts, `UNSEEN_RUN_OUT_S`; a loosened screw left standing
in its thread looked like that), or when the ring around the axis (`POST_CHECK_RING_M`) now lies at least `POST_CHECK_DEPTH_M`
deeper than in the reference view (the head's top became its seat). When an attempt's current said
"removed" but the post-check disagreed, a later attempt that found nothing to engage may confirm
the removal (`confirm_gone`): the socket came down lower on the same spot, or a second look.
Frames: `world`, `camera`; units: m, px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapid.errors import KinematicsError, PlanningError, WorkspaceViolation
from rapid.geometry import invert
from rapid.skills.removal.eye import Eye, reference_view, ring_depth, seat_profile
from rapid.skills.removal.params import (
    AHEAD_AREA_RATIO,
    AHEAD_DEPTH_M,
    POST_CHECK_DEPTH_M,
    UNSEEN_RUN_OUT_S,
)
from rapid.skills.removal.target import Target
from rapid.store.evidence import Evidence, PostCheck, SensorKind

__all__ = ["PostCheckResult", "pre_check", "post_check", "seen_gone_from", "confirm_gone"]


@dataclass(frozen=True)
class PostCheckResult:
    """gone: the camera confirms the head is gone; score in [0, 1]; detail: what it saw."""

    gone: bool
    score: float
    detail: str


def pre_check(eye: Eye, target: Target) -> None:
    """Record the post-check's reference view: where the head is and its ring's depth."""
    if not eye.available:
        return
    try:
        found, frame, q = eye.view(target)
    except (KinematicsError, WorkspaceViolation):
        return
    if found is None:
        target.reference = None
        return
    z_top = float((invert(frame.T_world_camera) @ np.append(target.p_world, 1.0))[2])
    target.reference = reference_view(frame, found, z_top, q)


def post_check(
    eye: Eye,
    target: Target,
    loaded_s: float | None = None,
    q_ahead: np.ndarray | None = None,
) -> PostCheckResult:
    """Look again from the reference view (see the module docstring); `loaded_s`: how long the
    attempt's current was loaded [s] (what is left to go on where the camera never saw the head:
    `UNSEEN_RUN_OUT_S`); `q_ahead`: the next fastener's view, to look from first
    (`seen_gone_from`): the arm goes there next anyway."""
    if not eye.available:
        return PostCheckResult(True, 0.0, "no camera: current profile only")
    if q_ahead is not None:
        seen = seen_gone_from(eye, target, q_ahead)
        if seen is not None:
            return seen
    ref = target.reference
    try:
        found, frame, _ = eye.view(target, None if ref is None else ref.q_view)
    except (KinematicsError, WorkspaceViolation) as exc:
        return PostCheckResult(False, 0.0, f"cannot look: {exc}")
    if found is None:
        if ref is None:  # the detector did not see this head before either: no evidence
            if loaded_s is not None and loaded_s >= UNSEEN_RUN_OUT_S:
                return PostCheckResult(
                    True,
                    0.5,
                    f"no head in view (none seen before either); a full run-out, "
                    f"loaded {loaded_s:.2f} s",
                )
            return PostCheckResult(
                False,
                0.0,
                "no head in view, but none was seen there before the attempt either, "
                f"and the current was loaded only {loaded_s or 0.0:.2f} s",
            )
        return PostCheckResult(True, 1.0, "no fastener head in view where it was")
    if ref is None or ref.ring_depth_m is None:
        return PostCheckResult(
            False, 0.0, "a head is in view and there is no reference view to compare"
        )
    z_after = ring_depth(frame, ref.u_px, ref.v_px, ref.z_top_m)
    if z_after is None:
        return PostCheckResult(False, 0.0, "no depth where the head was")
    deeper = z_after - ref.ring_depth_m
    if deeper >= POST_CHECK_DEPTH_M:
        return PostCheckResult(
            True,
            float(min(1.0, deeper / (2 * POST_CHECK_DEPTH_M))),
            f"where the head was the surface is {1000 * deeper:.1f} mm deeper: only its seat "
            "is left",
        )
    return PostCheckResult(False, 0.0, f"the head is still there ({1000 * deeper:+.1f} mm)")


def seen_gone_from(eye: Eye, target: Target, q_view: np.ndarray) -> PostCheckResult | None:
    """The post-check from another view, `q_view` (the next fastener's), in the full camera's
    window around where the reference view put the head's top. Two cues must agree, each
    against the head in place as the camera saw it on its axis before the attempt (`target.wide`):
    what the detector finds there (the head, or the rim of the hole it left, a stud) covers at
    most `AHEAD_AREA_RATIO` of the head's box, and the ring around it lies at least
    `AHEAD_DEPTH_M` deeper relative to the annulus just outside the head
    (`POST_CHECK_OUTER_M`: both depths from one frame, so the camera's pose errors cancel).
    None (look from the reference view instead) when it cannot say so: no wide reference, the
    spot outside the window from `q_view` (then the arm does not go there first), nothing
    detected there, or either cue says the head may be there. Only "gone" is taken from afar."""
    ref, wide = target.reference, target.wide
    if ref is None or ref.p_top_world is None or wide is None:
        return None
    if not eye.sees(ref.p_top_world, q_view):
        return None
    try:
        eye.cell.move_to_joints(q_view, label="check view")
    except (KinematicsError, PlanningError, WorkspaceViolation):
        return None
    look = eye.look_at(ref.p_top_world)
    profile = None if look is None else seat_profile(look)
    if profile is None:
        return None
    ring_above_outer, area = profile
    deeper = wide.ring_above_outer_m - ring_above_outer
    area_ratio = area / wide.box_area_m2
    if deeper < AHEAD_DEPTH_M or area_ratio > AHEAD_AREA_RATIO:
        return None
    return PostCheckResult(
        True,
        float(min(1.0, deeper / (2 * AHEAD_DEPTH_M))),
        f"seen from the next fastener's view: where the head was the surface is "
        f"{1000 * deeper:.1f} mm deeper against the seat around it, and what is left there "
        f"covers {area_ratio:.2f} of the head's box: only its seat is left",
    )


def confirm_gone(eye: Eye, target: Target) -> Evidence | None:
    """After an attempt whose current said "removed" but whose post-check did not agree, the
    socket found nothing to engage: the socket's contact height (a probe) or a second look
    may now confirm that the head is gone. Evidence: that attempt's current profile and this
    check (None: not confirmed)."""
    prof = target.removal_profile
    if prof is None or len(target.contacts) < 2 or target.contact_ref is None:
        return None
    on_head, now = target.contact_ref, target.contacts[-1]
    same_spot = float(np.linalg.norm((now.p_world - on_head.p_world)[:2])) < 0.002
    if same_spot and on_head.z_m - now.z_m >= POST_CHECK_DEPTH_M:
        check = PostCheck(
            method=SensorKind.PROBE,
            passed=True,
            score=1.0,
            detail=f"the socket came down {1000 * (on_head.z_m - now.z_m):.1f} mm lower "
            "than on the head, on the same spot: the head is gone",
        )
    else:
        seen = post_check(eye, target)
        if not seen.gone:
            return None
        check = PostCheck(
            method=SensorKind.CAMERA,
            passed=True,
            score=seen.score,
            detail=f"second look: {seen.detail}",
        )
    return Evidence(
        sensor=SensorKind.NUTRUNNER_CURRENT,
        skill="remove_fastener/confirm",
        current_profile=prof,
        post_check=check,
        notes="the removal profile of an earlier attempt, confirmed",
    )
