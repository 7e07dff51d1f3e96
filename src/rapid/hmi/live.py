"""`LiveFeed`: the running job's camera frames and nut-runner current, for the console.

It reads the run's device recording (`rapid.logs.RunRecorder`, attached to the cell by the job),
never the devices: the latest captured frame (JPEG, intrinsics, the camera's pose), so stored
detections (`world` frame) can be drawn on it and a click on it lifted to the pack; and the
current samples on the cell clock, cut per attempt with the recorder's clock pairs (an event's
wall time placed on the cell clock, as the MCAP log does).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["LiveFeed", "FrameInfo", "MAX_TRACE_POINTS"]

MAX_TRACE_POINTS = 400
"""Points of a current trace sent to a page (longer traces are thinned, peaks kept)."""


@dataclass(frozen=True)
class FrameInfo:
    """The latest frame: its index, cell time [s], size [px], K (3x3), `T_world_camera`."""

    index: int
    t_s: float
    width: int
    height: int
    K: np.ndarray
    T_world_camera: np.ndarray

    def project(self, p_world: np.ndarray) -> tuple[float, float] | None:
        """Pixel (u, v) of `p_world` [m], None when behind the camera."""
        T_cw = np.linalg.inv(self.T_world_camera)
        p = T_cw[:3, :3] @ np.asarray(p_world, dtype=float) + T_cw[:3, 3]
        if p[2] <= 1e-6:
            return None
        uvw = self.K @ p
        return float(uvw[0] / uvw[2]), float(uvw[1] / uvw[2])

    def project_many(self, p_world: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of points `p_world` (N, 3) [m]; NaN for a point behind the camera."""
        T_cw = np.linalg.inv(self.T_world_camera)
        p = np.asarray(p_world, dtype=float) @ T_cw[:3, :3].T + T_cw[:3, 3]
        uvw = p @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[p[:, 2] <= 1e-6] = np.nan
        return uv

    def ray_to_plane(self, u: float, v: float, z_world: float) -> np.ndarray | None:
        """Where the ray through pixel (u, v) meets the plane z = `z_world` (world [m])."""
        d_cam = np.linalg.inv(self.K) @ np.array([u, v, 1.0])
        R, o = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        d = R @ d_cam
        if abs(d[2]) < 1e-9:
            return None
        s = (z_world - o[2]) / d[2]
        if s <= 0:
            return None
        return o + s * d


class LiveFeed:
    """Frames and current of `recorder` (a `RunRecorder`; see the module docstring)."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder

    def token(self) -> tuple[int, int]:
        """Changes whenever a frame or a current sample arrives."""
        rec = self.recorder.recording
        return len(rec.frames), len(rec.current)

    @property
    def simulated(self) -> bool:
        return bool(self.recorder.recording.simulated)

    def latest_frame(self) -> tuple[FrameInfo, bytes] | None:
        rec = self.recorder.recording
        with self.recorder.lock:
            if not rec.frames:
                return None
            i = len(rec.frames) - 1
            f = rec.frames[i]
        info = FrameInfo(i, f.t_s, f.width, f.height, f.K.copy(), f.T_world_camera.copy())
        return info, f.jpeg

    def cell_of_wall(self, wall_s: float) -> float:
        """The cell time at wall time `wall_s` [s] (see `rapid.logs.mcap_log.Timeline`)."""
        rec = self.recorder.recording
        with self.recorder.lock:
            pairs = rec.clock
            if not rec.simulated or not pairs:
                return rec.cell0_s + (wall_s - rec.wall0_s)
            i = bisect.bisect_right(pairs, wall_s, key=lambda pair: pair[0]) - 1
            return pairs[max(i, 0)][1]

    def now_cell(self) -> float:
        return float(self.recorder.now())

    def trace(self, t0_cell: float, t1_cell: float | None) -> dict[str, Any]:
        """The current samples between cell times `t0_cell` and `t1_cell` (None: up to now):
        `t_s` (from `t0_cell`) and `current_a`, thinned to `MAX_TRACE_POINTS`. Only what the
        recorder pulled already (at the cell's own device calls: the console never calls a
        device from its thread)."""
        rec = self.recorder.recording
        with self.recorder.lock:
            samples = rec.current
            first = lambda sample: sample[0]  # noqa: E731 - the sample's cell time
            lo = bisect.bisect_left(samples, t0_cell, key=first)
            hi = (
                len(samples)
                if t1_cell is None
                else bisect.bisect_right(samples, t1_cell, key=first)
            )
            window = samples[lo:hi]
        t = np.array([s[0] for s in window], dtype=float)
        i = np.array([s[1] for s in window], dtype=float)
        if len(t) > MAX_TRACE_POINTS:  # min and max of each bin: a spike survives the thinning
            bins = np.array_split(np.arange(len(t)), MAX_TRACE_POINTS // 2)
            keep = sorted(
                {int(b[np.argmax(i[b])]) for b in bins} | {int(b[np.argmin(i[b])]) for b in bins}
            )
            t, i = t[keep], i[keep]
        return {
            "t_s": np.round(t - t0_cell, 4).tolist(),
            "current_a": np.round(i, 3).tolist(),
            "samples": len(window),
        }
