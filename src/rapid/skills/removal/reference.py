"""The servo's reference image: the desired feature s*, recorded once on a seated socket, kept.

Until the cell has a reference, s* is the image centre: the nominal hand-eye transform puts the
camera's optical axis through the head at the standoff in the view pose. That is where a
hand-eye calibration error and the arm's absolute positioning error enter. As eye-in-hand IBVS is
done in practice, the servo strategies record a reference image once: on the first fastener whose
socket seats (the current rises after the in-rush), the motor stops, the arm follows the seated
socket sideways (force mode with x and y compliant: `Arm.comply_laterally`) so the flange is over
the fastener's axis, the socket lifts off and the arm moves to the view pose of that seat (a fixed
offset in the tool frame, `poses.seat_to_view`), and the camera records where the head appears
(`ServoReference.h_camera`: its position in the camera frame); then the socket returns to the same
seat and the attempt goes on. The reference is saved in the store (event `skill.servo.reference`,
with the plan) and a later session on the same plan, such as a resumed run, starts with it
instead of recording a new one (it holds while the camera mount and the tool stay as they were).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rapid.errors import KinematicsError, PlanningError, WorkspaceViolation
from rapid.skills.removal.eye import Eye, head_depth
from rapid.skills.removal.params import ApproachParams
from rapid.skills.removal.poses import SERVO_REACH_M, plausible_depth, solve_task
from rapid.skills.unscrew import UnscrewParams, wait_for_contact

__all__ = [
    "ServoReference",
    "SERVO_REFERENCE_EVENT",
    "load_servo_reference",
    "save_servo_reference",
    "record_servo_reference",
]

SERVO_REFERENCE_EVENT = "skill.servo.reference"
"""The store event that saves a `ServoReference` with its plan."""


@dataclass(frozen=True)
class ServoReference:
    """The servo's desired feature, recorded on a seated socket (see the module docstring).

    h_camera: `(3,)` the head in the camera frame at the reference view [m] (s* = its x/z, y/z;
    the depth its z); part_id: the fastener it was recorded on; T_world_seat: the commanded TCP of
    the seat (spec model); lateral_m: how far the arm moved sideways to centre on the axis."""

    h_camera: np.ndarray
    part_id: str
    T_world_seat: np.ndarray
    lateral_m: float = 0.0

    @property
    def s_star(self) -> np.ndarray:
        """The desired normalised image position (x*, y*)."""
        return self.h_camera[:2] / self.h_camera[2]


def load_servo_reference(store, plan_id: str) -> ServoReference | None:
    """The plan's latest saved reference, or None (none saved, or one that does not parse:
    then a new one is recorded)."""
    events = store.events(plan_id=plan_id, kind=SERVO_REFERENCE_EVENT)
    if not events:
        return None
    d = events[-1].data
    try:
        h = np.asarray(d["h_camera"], dtype=float)
        T = np.asarray(d["T_world_seat"], dtype=float)
        ref = ServoReference(h, str(d["part_id"]), T, float(d.get("lateral_m", 0.0)))
    except (KeyError, TypeError, ValueError):
        return None
    ok = h.shape == (3,) and T.shape == (4, 4) and np.isfinite(h).all() and h[2] > 0
    return ref if ok and np.isfinite(T).all() else None


def save_servo_reference(store, ref: ServoReference, *, plan_id: str, run_id) -> None:
    store.append_event(
        SERVO_REFERENCE_EVENT,
        {
            "part_id": ref.part_id,
            "h_camera": ref.h_camera.tolist(),
            "T_world_seat": ref.T_world_seat.tolist(),
            "lateral_m": ref.lateral_m,
        },
        plan_id=plan_id,
        run_id=run_id,
        part_id=ref.part_id,
        actor="skills",
    )


def record_servo_reference(
    cell,
    eye: Eye,
    approach: ApproachParams,
    part_id: str,
    *,
    on_recorded: Callable[[ServoReference], None],
    unscrew_params: UnscrewParams,
) -> ServoReference | None:
    """With the socket seated in force mode: centre on the axis (lateral compliance), note the
    seat, lift off, look from the seat's view pose and record where the head is (`on_recorded`
    gets it at once); then come back onto the same seat, in force mode again. Returns the
    reference (None when it could not be recorded; the socket is back on the seat anyway)."""
    arm, spec = cell.arm, eye.spec
    lateral = float(arm.comply_laterally())
    T_seat = arm.T_world_tcp()
    arm.stop_force_mode()
    ref = None
    try:
        T_off = T_seat.copy()
        T_off[:3, 3] -= approach.above_m * T_seat[:3, 2]
        cell.move_linear(T_off, approach.retract_speed_m_s)
        q_view = cell.solve(T_seat @ eye.T_seat_view, neighbourhood_m=SERVO_REACH_M)
        cell.move_to_joints(q_view, label="reference view")
        found, frame = eye.look()
        if found is not None:
            Z = head_depth(frame, found)
            if Z is not None:
                K = frame.intrinsics
                x, y = (found.u_px - K.cx) / K.fx, (found.v_px - K.cy) / K.fy
                Z = plausible_depth(Z, frame.T_world_camera, x, y, float(T_seat[2, 3]))
                ref = ServoReference(np.array([x * Z, y * Z, Z]), part_id, T_seat, lateral)
                on_recorded(ref)
    except (KinematicsError, WorkspaceViolation, PlanningError):
        ref = None
    _, q_hover = solve_task(cell, T_seat, approach.hover_m)
    cell.move_to_joints(q_hover, label="hover")
    T_above = T_seat.copy()
    T_above[:3, 3] -= approach.above_m * T_seat[:3, 2]
    cell.move_linear(T_above, approach.approach_speed_m_s)
    t_arm = arm.motion_time_s
    arm.start_force_mode(spec.safety.contact_force_n)
    try:
        wait_for_contact(arm, T_above, unscrew_params, approach.descent_speed_m_s)
    finally:
        cell.clock.add(arm.motion_time_s - t_arm, "motion")
    return ref
