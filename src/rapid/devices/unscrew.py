"""The force-mode unscrew routine (the research cell's URScript routine, on the `Arm` interface).

1. move in a straight line to 1 cm above the fastener (along the TCP's approach axis),
2. switch to force mode, pushing `spec.safety.contact_force_n` (10 N) along the approach axis, and
   wait for contact (the TCP stops descending),
3. run the nut-runner in the loosening direction; the constant down-force keeps the socket on the
   fastener, so the TCP follows it up as it backs out,
4. stop when it has risen by the thread length (removed), when the board reports a stall (seized),
   or on a timeout; stop the nut-runner, leave force mode and retract.

The result carries the evidence the skills need: the outcome, how far the TCP rose, the motor
current trace. Frames: `T_world_fastener` is the TCP target at the fastener (z into it), in `world`.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rapid.devices import limits
from rapid.devices.interfaces import Arm, CurrentTrace, Direction, NutRunner
from rapid.errors import DeviceError
from rapid.geometry import translation

__all__ = ["unscrew", "UnscrewResult", "Outcome"]

Outcome = Literal["removed", "stalled", "no_contact", "timeout"]


@dataclass(frozen=True)
class UnscrewResult:
    """outcome; rise_m: how far the TCP followed the fastener up [m]; contact_depth_m: where the
    socket met it, below the approach pose [m]; duration_s: the whole routine [s]; current: the
    nut-runner's samples while it ran; T_world_tcp_end: the TCP after the retract; events: what
    happened, in order."""

    outcome: Outcome
    rise_m: float
    contact_depth_m: float
    duration_s: float
    current: CurrentTrace
    T_world_tcp_end: np.ndarray
    events: list[str] = field(default_factory=list)


def _depth(T_above: np.ndarray, T: np.ndarray) -> float:
    """How far `T` lies below `T_above` along the approach axis (T_above's z) [m]."""
    return float(T_above[:3, 2] @ (T[:3, 3] - T_above[:3, 3]))


def unscrew(
    arm: Arm,
    nutrunner: NutRunner,
    T_world_fastener: np.ndarray,
    *,
    thread_length_m: float,
    pitch_m: float = 0.00125,
    rpm: float | None = None,
    force_n: float | None = None,
    approach_m: float = 0.01,
    retract_m: float = 0.03,
    approach_speed_m_s: float = 0.05,
    removed_fraction: float = 0.9,
    timeout_s: float | None = None,
    poll_s: float = 0.01,
) -> UnscrewResult:
    """Back a fastener out with the arm in force mode (see the module docstring).

    thread_length_m / pitch_m: the engaged thread (the removal criterion and the default timeout);
    rpm: nut-runner speed (default 60 % of the tool's maximum); force_n: down-force (default
    `spec.safety.contact_force_n`); removed_fraction: the share of the thread length the TCP must
    rise to call the fastener removed. Targets are checked against the workspace before any motion.
    """
    spec = arm.spec
    force = spec.safety.contact_force_n if force_n is None else force_n
    rpm = 0.6 * spec.tool.max_rpm if rpm is None else rpm
    limits.check_rpm(spec, rpm)
    limits.check_force(spec, force)
    T_fastener = limits.check_tcp_target(spec, T_world_fastener)
    T_above = T_fastener @ translation(0.0, 0.0, -approach_m)
    limits.check_tcp_target(spec, T_above)
    limits.check_tcp_target(spec, T_above @ translation(0.0, 0.0, -retract_m))
    if timeout_s is None:
        turns = thread_length_m / pitch_m
        timeout_s = 2.0 * turns / (rpm / 60.0) + 2.0
    events: list[str] = []
    t_start = time.monotonic()

    arm.move_linear(T_above, approach_speed_m_s)
    events.append("approached")
    outcome: Outcome = "timeout"
    rise = contact = 0.0
    t_run = None
    try:
        arm.start_force_mode(force)
        events.append(f"force mode {force:g} N")
        contact = _wait_for_contact(arm, T_above, approach_m, poll_s, approach_speed_m_s)
        if contact is None:
            outcome, contact = "no_contact", 0.0
            events.append("no contact")
        else:
            events.append(f"contact at {contact * 1000:.1f} mm")
            t_run = time.monotonic()
            nutrunner.run(Direction.loosen(), rpm=rpm)
            events.append(f"nut-runner on at {rpm:g} rpm")
            deadline = t_run + timeout_s
            while True:
                rise = contact - _depth(T_above, arm.T_world_tcp())
                if rise >= removed_fraction * thread_length_m:
                    outcome = "removed"
                    break
                if nutrunner.status().fault == "STALL":
                    outcome = "stalled"
                    break
                if time.monotonic() >= deadline:
                    outcome = "timeout"
                    break
                time.sleep(poll_s)
            events.append(f"{outcome} after rising {rise * 1000:.1f} mm")
    finally:
        with contextlib.suppress(DeviceError):
            nutrunner.stop()
        events.append("nut-runner off")
        arm.stop_force_mode()
        events.append("force mode off")
    T_now = arm.T_world_tcp()
    T_retract = T_now @ translation(0.0, 0.0, -retract_m)
    if spec.workspace.violation(T_retract[:3, 3]) is not None:
        T_retract = T_above @ translation(0.0, 0.0, -retract_m)
    arm.move_linear(T_retract, approach_speed_m_s)
    events.append("retracted")
    current = (
        nutrunner.current(since_s=t_run)
        if t_run is not None
        else CurrentTrace(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))
    )
    return UnscrewResult(
        outcome=outcome,
        rise_m=rise,
        contact_depth_m=contact,
        duration_s=time.monotonic() - t_start,
        current=current,
        T_world_tcp_end=arm.T_world_tcp(),
        events=events,
    )


def _wait_for_contact(
    arm: Arm, T_above: np.ndarray, approach_m: float, poll_s: float, speed_m_s: float
) -> float | None:
    """Depth below the approach pose where the TCP stopped descending, or None if it went more than
    twice the approach distance down (nothing there) or never settled."""
    deadline = time.monotonic() + 3.0 * approach_m / speed_m_s + 1.0
    still_since = None
    last = _depth(T_above, arm.T_world_tcp())
    while time.monotonic() < deadline:
        time.sleep(poll_s)
        depth = _depth(T_above, arm.T_world_tcp())
        if depth > 2.0 * approach_m:
            return None
        if abs(depth - last) < 1e-4 and depth > 0.5 * approach_m:
            still_since = still_since or time.monotonic()
            if time.monotonic() - still_since >= 5 * poll_s:
                return depth
        else:
            still_since = None
        last = depth
    return None
