"""The wrist camera as the removal skills use it: look near the axis, the head's depth, the ring.

`Eye.look` captures the region-of-interest camera (its frame period goes to the cell's clock) and
returns the detection nearest the optical axis (`Sighting`) within a gate; `view` moves the camera
over a target first. Frames: `world`, `camera`; units: m, px.
"""

from __future__ import annotations

import math

import numpy as np

from rapid.skills.removal.params import POST_CHECK_RING_M, ServoParams
from rapid.skills.removal.poses import camera_view_pose, seat_to_view
from rapid.skills.removal.target import Sighting, Target

__all__ = ["Eye", "head_depth", "ring_depth", "occluded"]

VIEW_GATE_PX = 25.0
"""The gate of the pre- and post-check views (tighter than the servo's) [px]."""


def head_depth(frame, sighting: Sighting) -> float | None:
    """Median depth over the central half of the box (the head, not the cover around it) [m]."""
    bx = sighting.detection.box_xyxy
    u, v = sighting.u_px, sighting.v_px
    cu, cv, hw, hh = u + 0.5, v + 0.5, (bx[2] - bx[0]) / 4, (bx[3] - bx[1]) / 4
    b = np.array([cu - hw, cv - hh, cu + hw + 1, cv + hh + 1]).astype(int)
    patch = frame.depth_m[max(b[1], 0) : b[3], max(b[0], 0) : b[2]]
    z = patch[patch > 0]
    return float(np.median(z)) if z.size >= 3 else None


def ring_depth(frame, u: float, v: float, z_m: float) -> float | None:
    """Median depth of the ring `POST_CHECK_RING_M` around (u, v) at depth `z_m` [m] (None: too
    few valid pixels within 15 mm of `z_m`)."""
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


def occluded(frame) -> bool:
    """Something near the camera fills the view (the arm itself): no view of the cover."""
    d = frame.depth_m[frame.depth_m > 0]
    return d.size < 0.5 * frame.depth_m.size or float(np.median(d)) < 0.6 * 0.30


class Eye:
    """The cell's region-of-interest camera with the head detector (`params`: its gate, frame
    period and standoff)."""

    def __init__(self, cell, spec, detector, params: ServoParams) -> None:
        self.cell = cell
        self.spec = spec
        self.detector = detector
        self.params = params

    @property
    def T_seat_view(self) -> np.ndarray:
        """The servo's seat-to-view offset at the standoff (`poses.seat_to_view`)."""
        return seat_to_view(self.spec, self.params.standoff_m)

    @property
    def available(self) -> bool:
        return self.cell.roi_camera is not None

    def view_pose(self, p_world: np.ndarray, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(T, q) that puts the camera's axis through `p_world` at the standoff."""
        return camera_view_pose(self.cell, self.spec, self.T_seat_view, p_world, first)

    def look(self, gate_px: float | None = None) -> tuple[Sighting | None, object]:
        """Capture; the detection nearest the optical axis within the gate (or None), and the frame."""
        frame = self.cell.roi_camera.capture()
        self.cell.clock.add(self.params.frame_s, "camera")
        K = frame.intrinsics
        dets = self.detector.detect(frame.color)
        gate = self.params.gate_px if gate_px is None else gate_px
        best, best_d = None, math.inf
        for d in dets:
            u = 0.5 * (d.box_xyxy[0] + d.box_xyxy[2]) - 0.5
            v = 0.5 * (d.box_xyxy[1] + d.box_xyxy[3]) - 0.5
            dist = math.hypot(u - K.cx, v - K.cy)
            if dist < gate and dist < best_d:
                best, best_d = Sighting(d, u, v), dist
        return best, frame

    def view(self, target: Target, q: np.ndarray | None = None):
        """Move the camera over the target's estimate (or to the configuration `q` of an earlier
        view) and capture: (sighting or None, frame, q)."""
        if q is not None:
            self.cell.move_to_joints(q, label="check view")
            found, frame = self.look(gate_px=VIEW_GATE_PX)
            return found, frame, q
        _, q = self.view_pose(target.p_world)
        self.cell.move_to_joints(q, label="check view")
        found, frame = self.look(gate_px=VIEW_GATE_PX)
        if found is None and occluded(frame):
            _, q = self.view_pose(target.p_world, first=1)
            self.cell.move_to_joints(q, label="check view")
            found, frame = self.look(gate_px=VIEW_GATE_PX)
        return found, frame, q
