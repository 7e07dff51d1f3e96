"""The wrist camera as the removal skills use it: look near the axis, the head's depth, the ring.

`Eye.look` captures the region-of-interest camera (its frame period goes to the cell's clock) and
returns the detection nearest the optical axis (`Sighting`) within a gate; `view` moves the camera
over a target first. `look_at` captures the full camera and looks in a window around a point away
from the axis (a post-check from the next fastener's view); `prepare_view` fixes the view pose the
next `view_pose` of that point returns, so a view reached ahead of time is not solved afresh
(which could pick another configuration). Frames: `world`, `camera`; units: m, px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rapid.devices.interfaces import RGBDFrame
from rapid.geometry import invert
from rapid.kinematics.fk import forward_kinematics
from rapid.skills.removal.params import POST_CHECK_OUTER_M, POST_CHECK_RING_M, ServoParams
from rapid.skills.removal.poses import camera_view_pose, seat_to_view
from rapid.skills.removal.target import ReferenceView, Sighting, Target, WideReference

__all__ = [
    "Eye",
    "PointLook",
    "head_depth",
    "ring_depth",
    "occluded",
    "deproject",
    "window",
    "reference_view",
    "seat_profile",
    "box_area_m2",
]

VIEW_GATE_PX = 25.0
"""The gate of the pre- and post-check views (tighter than the servo's) [px]."""
WINDOW_PX = 96
"""Side of the window `Eye.look_at` looks in (the twin's region-of-interest renders') [px]."""


@dataclass(frozen=True)
class PointLook:
    """What `Eye.look_at` saw: the detection nearest the point (None: none), the window around
    it (a frame of its own), where the point lies in that window (u, v) [px] and its depth [m]."""

    found: Sighting | None
    frame: RGBDFrame
    u_px: float
    v_px: float
    z_m: float


def head_depth(frame, sighting: Sighting) -> float | None:
    """Median depth over the central half of the box (the head, not the cover around it) [m]."""
    bx = sighting.detection.box_xyxy
    u, v = sighting.u_px, sighting.v_px
    cu, cv, hw, hh = u + 0.5, v + 0.5, (bx[2] - bx[0]) / 4, (bx[3] - bx[1]) / 4
    b = np.array([cu - hw, cv - hh, cu + hw + 1, cv + hh + 1]).astype(int)
    patch = frame.depth_m[max(b[1], 0) : b[3], max(b[0], 0) : b[2]]
    z = patch[patch > 0]
    return float(np.median(z)) if z.size >= 3 else None


def ring_depth(
    frame, u: float, v: float, z_m: float, radii_m: tuple[float, float] = POST_CHECK_RING_M
) -> float | None:
    """Median depth of the ring `radii_m` (default `POST_CHECK_RING_M`) around (u, v) at depth
    `z_m` [m] (None: too few valid pixels within 15 mm of `z_m`)."""
    K = frame.intrinsics
    px_per_m = K.fx / max(z_m, 1e-3)
    vv, uu = np.mgrid[0 : K.height, 0 : K.width]
    d = np.hypot(uu - u, vv - v) / px_per_m
    ring = (d >= radii_m[0]) & (d <= radii_m[1]) & (frame.depth_m > 0)
    vals = frame.depth_m[ring]
    # the sensor's ghosts and flying pixels on metal lie centimetres off: keep a band
    vals = vals[np.abs(vals - z_m) < 0.015]
    if vals.size < 5:
        return None
    return float(np.median(vals))


def reference_view(frame, sighting: Sighting, z_top_m: float, q: np.ndarray) -> ReferenceView:
    """The post-check's reference from `frame`, where `sighting` is the head with its top at
    depth `z_top_m`, seen from the configuration `q`."""
    u, v = sighting.u_px, sighting.v_px
    return ReferenceView(
        u,
        v,
        ring_depth(frame, u, v, z_top_m),
        z_top_m,
        np.array(q, dtype=float),
        deproject(frame, u, v, z_top_m),
    )


def seat_profile(look: PointLook) -> tuple[float, float] | None:
    """From a `look_at`: how far the ring around the sighting's centre lies above the annulus
    just outside a head [m], and the sighting's box area [m^2]; None without a sighting or
    depth there."""
    if look.found is None:
        return None
    u, v, z = look.found.u_px, look.found.v_px, look.z_m
    ring = ring_depth(look.frame, u, v, z)
    outer = ring_depth(look.frame, u, v, z, POST_CHECK_OUTER_M)
    if ring is None or outer is None:
        return None
    return outer - ring, box_area_m2(look.frame, look.found, z)


def box_area_m2(frame, sighting: Sighting, z_m: float) -> float:
    """The area the sighting's box covers at depth `z_m` [m^2]."""
    K = frame.intrinsics
    return sighting.area_px * (z_m / K.fx) * (z_m / K.fy)


def deproject(frame, u: float, v: float, z_m: float) -> np.ndarray:
    """The point the pixel (u, v) sees at depth `z_m`, in `world` [m]."""
    K = frame.intrinsics
    c = np.array([(u - K.cx) / K.fx * z_m, (v - K.cy) / K.fy * z_m, z_m, 1.0])
    return (np.asarray(frame.T_world_camera) @ c)[:3]


def window(frame, u: float, v: float, side_px: int = WINDOW_PX) -> RGBDFrame | None:
    """The `side_px` square of `frame` centred on (u, v) as a frame of its own (its intrinsics
    shifted), or None where it does not lie inside the frame."""
    K = frame.intrinsics
    u0, v0 = round(u + 0.5 - side_px / 2), round(v + 0.5 - side_px / 2)
    if u0 < 0 or v0 < 0 or u0 + side_px > K.width or v0 + side_px > K.height:
        return None
    rows, cols = slice(v0, v0 + side_px), slice(u0, u0 + side_px)
    return RGBDFrame(
        frame.color[rows, cols].copy(),
        frame.depth_m[rows, cols].copy(),
        K.model_copy(update=dict(width=side_px, height=side_px, cx=K.cx - u0, cy=K.cy - v0)),
        frame.T_world_camera,
        frame.timestamp_s,
        dict(frame.meta),
    )


def _project(K, T_world_camera: np.ndarray, p_world: np.ndarray) -> tuple[float, float, float]:
    """Where `p_world` appears in the image (u, v) [px] and its depth [m]."""
    c = invert(T_world_camera) @ np.append(np.asarray(p_world, dtype=float), 1.0)
    z = float(c[2])
    if z <= 0:
        return math.nan, math.nan, z
    return K.fx * c[0] / z + K.cx, K.fy * c[1] / z + K.cy, z


def _in_window(K, T_world_camera: np.ndarray, p_world: np.ndarray) -> bool:
    u, v, z = _project(K, T_world_camera, p_world)
    if z <= K.depth_min_m:
        return False
    half = WINDOW_PX / 2
    return half <= u + 0.5 <= K.width - half and half <= v + 0.5 <= K.height - half


def occluded(frame) -> bool:
    """Something near the camera fills the view (the arm itself): no view of the cover."""
    d = frame.depth_m[frame.depth_m > 0]
    return d.size < 0.5 * frame.depth_m.size or float(np.median(d)) < 0.6 * 0.30


class Eye:
    """The cell's region-of-interest camera with the head detector (`params`: its gate, frame
    period and standoff)."""

    def __init__(
        self, cell, spec, detector, params: ServoParams, hover_m: float | None = None
    ) -> None:
        self.cell = cell
        self.spec = spec
        self.detector = detector
        self.params = params
        self.hover_m = hover_m
        """The hover above the seat a view is followed by (`poses.camera_view_pose`)."""
        self._prepared: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
        self._last_look: tuple[Sighting | None, RGBDFrame] | None = None

    @property
    def T_seat_view(self) -> np.ndarray:
        """The servo's seat-to-view offset at the standoff (`poses.seat_to_view`)."""
        return seat_to_view(self.spec, self.params.standoff_m)

    @property
    def available(self) -> bool:
        return self.cell.roi_camera is not None

    def view_pose(self, p_world: np.ndarray, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(T, q) that puts the camera's axis through `p_world` at the standoff (the prepared
        one, once, when `prepare_view` fixed it for this point)."""
        prepared, self._prepared = self._prepared, None
        if first == 0 and prepared is not None and np.array_equal(prepared[0], p_world):
            return prepared[1][0].copy(), prepared[1][1].copy()
        return camera_view_pose(
            self.cell, self.spec, self.T_seat_view, p_world, first, self.hover_m
        )

    def prepare_view(self, p_world: np.ndarray) -> np.ndarray:
        """Solve the view of `p_world` now (from the arm's current configuration) and keep it
        for the next `view_pose(p_world)`; returns its configuration. `KinematicsError` or
        `WorkspaceViolation` without one."""
        p = np.array(p_world, dtype=float)
        T, q = camera_view_pose(self.cell, self.spec, self.T_seat_view, p, 0, self.hover_m)
        self._prepared = (p, (T, q))
        return q.copy()

    def look(self, gate_px: float | None = None) -> tuple[Sighting | None, object]:
        """Capture; the detection nearest the optical axis within the gate (or None), and the frame."""
        frame = self.cell.roi_camera.capture()
        self.cell.clock.add(self.params.frame_s, "camera")
        K = frame.intrinsics
        gate = self.params.gate_px if gate_px is None else gate_px
        found = self._nearest(frame, K.cx, K.cy, gate)
        self._last_look = (found, frame)
        return found, frame

    def sees(self, p_world: np.ndarray, q: np.ndarray) -> bool:
        """From `q`, `p_world` would lie in front of the full camera and far enough inside its
        image for `look_at`'s window (the model's pose: the arm does not move)."""
        camera = self.cell.camera
        if camera is None:
            return False
        T_world_camera = forward_kinematics(self.spec, q)["camera"]  # the model's, as a frame's
        return _in_window(camera.intrinsics, T_world_camera, p_world)

    def look_at(self, p_world: np.ndarray) -> PointLook | None:
        """Capture the full camera and look in the window around where `p_world` appears (the
        detection nearest it within `VIEW_GATE_PX`); None when the cell has no full camera, or
        the point lies nearer than the sensor's range or too near the image's edge for the
        window."""
        camera = self.cell.camera
        if camera is None:
            return None
        frame = camera.capture()
        self.cell.clock.add(self.params.frame_s, "camera")
        K = frame.intrinsics
        if not _in_window(K, frame.T_world_camera, p_world):
            return None
        u, v, z = _project(K, frame.T_world_camera, p_world)
        win = window(frame, u, v)
        if win is None:
            return None
        u_w, v_w = u - (K.cx - win.intrinsics.cx), v - (K.cy - win.intrinsics.cy)
        return PointLook(self._nearest(win, u_w, v_w, VIEW_GATE_PX), win, u_w, v_w, z)

    def wide_reference(self, p_top_world: np.ndarray) -> WideReference | None:
        """The head whose top is at `p_top_world` as the last `look` saw it, on the camera's axis
        (the region-of-interest frame is the full camera's window there: no capture), before the
        attempt (None: no head in that look, or no depth)."""
        if self._last_look is None or self._last_look[0] is None:
            return None
        found, frame = self._last_look
        z = _project(frame.intrinsics, frame.T_world_camera, p_top_world)[2]
        profile = seat_profile(PointLook(found, frame, found.u_px, found.v_px, z))
        return None if profile is None else WideReference(*profile)

    def _nearest(self, frame, u0: float, v0: float, gate: float) -> Sighting | None:
        best, best_d = None, math.inf
        for d in self.detector.detect(frame.color):
            u = 0.5 * (d.box_xyxy[0] + d.box_xyxy[2]) - 0.5
            v = 0.5 * (d.box_xyxy[1] + d.box_xyxy[3]) - 0.5
            dist = math.hypot(u - u0, v - v0)
            if dist < gate and dist < best_d:
                best, best_d = Sighting(d, u, v), dist
        return best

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
