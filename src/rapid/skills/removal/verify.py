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

from rapid.errors import KinematicsError, WorkspaceViolation
from rapid.geometry import invert
from rapid.skills.removal.eye import Eye, ring_depth
from rapid.skills.removal.params import POST_CHECK_DEPTH_M, UNSEEN_RUN_OUT_S
from rapid.skills.removal.target import ReferenceView, Target
from rapid.store.evidence import Evidence, PostCheck, SensorKind

__all__ = ["PostCheckResult", "pre_check", "post_check", "confirm_gone"]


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
    u, v = found.u_px, found.v_px
    z_top = float((invert(frame.T_world_camera) @ np.append(target.p_world, 1.0))[2])
    target.reference = ReferenceView(u, v, ring_depth(frame, u, v, z_top), z_top, q)


def post_check(eye: Eye, target: Target, loaded_s: float | None = None) -> PostCheckResult:
    """Look again from the reference view (see the module docstring); `loaded_s`: how long the
    attempt's current was loaded [s] (what is left to go on where the camera never saw the head:
    `UNSEEN_RUN_OUT_S`)."""
    if not eye.available:
        return PostCheckResult(True, 0.0, "no camera: current profile only")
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
