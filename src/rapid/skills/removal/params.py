"""The removal skills' tunables: approach, servo, retries; the post-check's ring; learning.

Frames and units: SI (m, m/s, s, px).
"""

from __future__ import annotations

from dataclasses import dataclass

from rapid.devices.interfaces import FORCE_MODE_SPEED_M_S

__all__ = [
    "ApproachParams",
    "ServoParams",
    "RetryPolicy",
    "POST_CHECK_DEPTH_M",
    "UNSEEN_RUN_OUT_S",
    "POST_CHECK_RING_M",
    "POST_CHECK_OUTER_M",
    "AHEAD_AREA_RATIO",
    "AHEAD_DEPTH_M",
    "LEARN_MIN",
]

UNSEEN_RUN_OUT_S = 0.40
"""Where the camera saw no head before the attempt, nor after it, its absence proves nothing: the
removal then rests on the current alone, and only a full run-out counts, loaded at least this
long [s] (half of a 10-turn M6 run-out, `UnscrewParams`; genuine removals on the twin loaded
0.54 s and more, three screws left standing in their threads on a pack the detector sees poorly
loaded 0.21-0.24 s and passed the judge's 0.20 s)."""

POST_CHECK_DEPTH_M = 0.0015
"""How much deeper the ring must lie after the attempt than before it (screw heads stand 4 mm
proud, nuts more; the depth is quantised to 1 mm at the servo's standoff) [m]."""
POST_CHECK_RING_M = (0.0045, 0.006)
"""Inner and outer radius of the ring around the fastener's axis the post-check measures (on any
head: M6 screw heads 7 mm, M8 nuts 6.5 mm in radius; outside the stud a removed nut leaves, 4 mm) [m]."""
POST_CHECK_OUTER_M = (0.008, 0.010)
"""Inner and outer radius of the annulus just outside every head, on the surface it is seated on:
a look from another view compares the ring with it in the same frame (the camera's pose errors
cancel there; removing the head leaves it as it was) [m]."""
AHEAD_AREA_RATIO = 0.6
AHEAD_DEPTH_M = 0.002
"""From another view (`verify.seen_gone_from`) a head is gone only where both cues say so: what
the detector finds at its place covers at most `AHEAD_AREA_RATIO` of the head's box before the
attempt, and the ring lies at least `AHEAD_DEPTH_M` deeper against the annulus around it. Each
cue alone can be fooled by a view's geometry; together they never were. Pack seeds 1 and 2 with
the hand-eye error at 1 deg, 229 pairs of neighbours 4-11 cm apart: heads in place had box
ratios 0.38-2.6 (0.38-0.47 where the head's boss merges with it in the first view) and depths
-3 to +3 mm, never both past the bars (at most 1.0 mm where the ratio passed, at least 0.85
where the depth did); removed heads mostly 0.14-0.42 and 1-10 mm, 167 of 194 past both with the
reference from the region-of-interest frame (195 of 229 from a full frame) [-, m]."""
LEARN_MIN = 3
"""Seated fasteners needed before `servo_retry` applies the learnt systematic offset."""


@dataclass(frozen=True)
class ApproachParams:
    """hover_m: transfer height above the head; above_m: the paper's 1 cm (where force mode
    starts); approach / retract speeds [m/s] (the straight lines along the fastener's axis, at a
    UR `moveL`'s default 0.25 m/s: the last centimetre is the force mode's); descent_speed_m_s:
    the force-mode descent's (the arm's force-mode speed cap), which the wait for contact
    allows for."""

    hover_m: float = 0.05
    above_m: float = 0.01
    approach_speed_m_s: float = 0.25
    retract_speed_m_s: float = 0.25
    descent_speed_m_s: float = FORCE_MODE_SPEED_M_S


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
class RetryPolicy:
    """max_attempts per part; spiral_m: offsets tried around the estimate after a miss [m] (two
    rings of three, the outer turned by 60 deg: with the 6 in extension's 4.3 mm capture radius
    they cover estimates up to ~8 mm off); a second pass retries, with the learnt offset, the
    fasteners missed before it was learnt; ask_human: hand a part over when every try failed."""

    max_attempts: int = 8
    spiral_m: tuple[float, ...] = (0.0025, 0.0025, 0.0025, 0.0045, 0.0045, 0.0045)
    ask_human: bool = True
