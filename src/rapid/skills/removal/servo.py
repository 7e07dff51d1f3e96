"""Translation-only image-based visual servoing onto a fastener head (the paper's law).

Normalised image error e = s - s*, the point feature's interaction matrix at the head's median
depth Z, camera velocity v = -lambda L^+ e, one straight TCP step per frame until |e| is within
`ServoParams.tol_px` or the iteration cap. s* is the reference image's (`ServoReference`) once the
cell has one, else the image centre. A converged view gives the head's position (without a
reference: the ray through the feature at the head's height from the scan) or, with a reference,
the seat: the view that would put the head where the reference saw it, moved back by the
seat-to-view offset. Frames: `world`, `camera`; units: m, px.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rapid.geometry import invert
from rapid.skills.removal.eye import Eye, head_depth, reference_view
from rapid.skills.removal.params import ServoParams
from rapid.skills.removal.poses import plausible_depth
from rapid.skills.removal.reference import ServoReference
from rapid.skills.removal.target import Target

__all__ = ["ServoResult", "visual_servo"]


@dataclass(frozen=True)
class ServoResult:
    """converged: the error fell within the tolerance (or the iteration cap ended it on the
    target); p_head: the refined head (or seat) position in `world` [m]; why: why not (empty
    when converged; "iteration cap" when the cap ended it)."""

    converged: bool
    p_head: np.ndarray | None
    why: str = ""


def visual_servo(
    cell,
    eye: Eye,
    params: ServoParams,
    reference: ServoReference | None,
    target: Target,
    checkpoint: Callable[[], None],
) -> ServoResult:
    """Servo onto `target` (see the module docstring); updates the target's view (its post-check
    reference, the view and seat orientations, the head's area at the standoff)."""
    sp = params
    ref = reference if sp.use_reference else None
    s_star = np.zeros(2) if ref is None else ref.s_star
    z_head = float(target.p_world[2])
    _, q = eye.view_pose(target.p_world)
    cell.move_to_joints(q, label="servo view")
    p_head = None
    for it in range(sp.max_iterations):
        checkpoint()
        found, frame = eye.look()
        if found is None and it == 0:  # occluded or out of view: look from the other side
            _, q = eye.view_pose(target.p_world, first=1)
            cell.move_to_joints(q, label="servo view")
            found, frame = eye.look()
        if found is None:
            return ServoResult(False, None, f"target lost at iteration {it}")
        u, v = found.u_px, found.v_px
        K = frame.intrinsics
        x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy
        Z = head_depth(frame, found)
        if Z is None:
            return ServoResult(False, None, "no depth on the target")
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
            Z_head = plausible_depth(Z, T_wc, x, y, z_head)
            T_v = T_tcp.copy()
            T_v[:3, 3] += T_wc[:3, :3] @ (Z_head * np.array([x, y, 1.0]) - ref.h_camera)
            p_head = (T_v @ invert(eye.T_seat_view))[:3, 3]
        target.reference_area_px = found.area_px * (Z / sp.standoff_m) ** 2
        # the view is the post-check's reference (the same configuration later): the head
        # as first seen, never its empty seat
        if target.reference is None or not target.servoed:
            z_top = float((invert(T_wc) @ np.append(p_head, 1.0))[2])
            view = reference_view(frame, found, z_top, cell.arm.joint_positions())
            # a view whose ring the sensor's ghosts spoilt does not replace a usable one
            if (
                view.ring_depth_m is not None
                or target.reference is None
                or target.reference.ring_depth_m is None
            ):
                target.reference = view
        target.R_view = T_tcp[:3, :3]
        target.R_seat = T_tcp[:3, :3].copy()  # the approach keeps the view's orientation
        if float(np.linalg.norm(e)) * K.fx <= sp.tol_px:
            return ServoResult(True, p_head)
        L = np.array([[-1.0 / Z, 0.0, x / Z], [0.0, -1.0 / Z, y / Z]])
        v_cam = -sp.gain * (np.linalg.pinv(L) @ e)
        T = cell.arm.T_world_tcp()
        T[:3, 3] += T_wc[:3, :3] @ v_cam
        cell.move_linear(T, 0.1, label="servo step")
    return ServoResult(True, p_head, "iteration cap")
