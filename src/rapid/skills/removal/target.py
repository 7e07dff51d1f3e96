"""What the removal skills know about one fastener while they work on it (typed views).

Frames: `world`; units: m, px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rapid.perception.detector import Detection2D
from rapid.store.evidence import CurrentProfile

__all__ = ["Target", "ReferenceView", "WideReference", "Contact", "Sighting"]


@dataclass(frozen=True)
class Sighting:
    """A detection near the camera's axis: the detector's box and its centre (u, v) [px]."""

    detection: Detection2D
    u_px: float
    v_px: float

    @property
    def area_px(self) -> float:
        b = self.detection.box_xyxy
        return float((b[2] - b[0]) * (b[3] - b[1]))


@dataclass(frozen=True)
class ReferenceView:
    """The post-check's reference: where the head appeared (u, v) [px], the median depth of the
    ring around it (`POST_CHECK_RING_M`; None when the sensor's ghosts spoilt it) [m], the head
    top's depth [m], the arm configuration `q_view` (7,) to look from again, and where this view
    put the head's top in `world` [m] (None: unknown)."""

    u_px: float
    v_px: float
    ring_depth_m: float | None
    z_top_m: float
    q_view: np.ndarray
    p_top_world: np.ndarray | None = None


@dataclass(frozen=True)
class WideReference:
    """The head in place as the camera saw it on its axis before the attempt, for a post-check from
    another view (`verify.seen_gone_from`): how far the ring around its axis lay above the
    annulus just outside it (`POST_CHECK_RING_M`, `POST_CHECK_OUTER_M`) [m], and the area of its
    box at its depth [m^2]."""

    ring_above_outer_m: float
    box_area_m2: float


@dataclass(frozen=True)
class Contact:
    """Where force mode met something: the TCP position `p_world` (3,) and its height z [m]."""

    p_world: np.ndarray
    z_m: float


@dataclass
class Target:
    """One fastener in work.

    p_world: the current estimate of the head (None: no pose to try); source: where the pose came
    from (`PartSource` value); reference_area_px: the head's box area scaled to the standoff;
    reference: the post-check's reference view; removal_profile: the current profile of an attempt
    whose post-check disagreed (kept for a later confirmation); R_view: the servo view's
    orientation; contacts: every contact so far; contact_ref: the contact of that attempt;
    servoed: a servo converged on it; R_seat: the orientation the approach keeps; wide: the
    head in place in the full camera (a post-check from another view); notes: why not.
    """

    part_id: str
    p_world: np.ndarray | None
    source: str
    reference_area_px: float | None = None
    reference: ReferenceView | None = None
    removal_profile: CurrentProfile | None = None
    R_view: np.ndarray | None = None
    contacts: list[Contact] = field(default_factory=list)
    contact_ref: Contact | None = None
    servoed: bool = False
    R_seat: np.ndarray | None = None
    wide: WideReference | None = None
    notes: list[str] = field(default_factory=list)
