"""The force-mode unscrew routine (`unscrew`) and the reading of its current (`judge_current`).

One routine, used by the removal skills and by the tests of the drivers: on any `Cell` (the twin's
devices on simulated time, or the real drivers on the wall clock):

1. a straight line to the approach pose 1 cm above the fastener (along the TCP's approach axis),
2. force mode, pushing `spec.safety.contact_force_n` (10 N) along that axis, until the socket meets
   something (the TCP stops descending) within `contact_window_m`; nothing there: the motor never
   runs (`no_engagement`),
3. the nut-runner loosening; the constant down-force keeps the socket on the fastener, so the TCP
   follows it up as it backs out; optionally, on the first seat (`on_seated`), the motor stops and
   the caller records what it needs (the servo reference), then the motor goes on,
4. every `chunk_s` the current since the start is judged (`judge_current`) until it says done;
   the nut-runner stops, force mode ends, a latched fault is reset, the TCP retracts.

The outcome vocabulary is `rapid.skills.results.Signature`, from the current profile (the
research's evidence): an in-rush at start, a rise on engagement, the break-away peak, the run-out
over the thread, then low steady free spin is `removed`; never loaded (the socket did not seat):
`no_engagement`; loaded briefly and collapsed before any run-out: `cam_out`; the stall level or the
board's `STALL` latch: `stall`; still loaded when time ran out: `incomplete`.

Units: A, s, m; frames: `world`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rapid.devices import limits
from rapid.devices.interfaces import CurrentTrace, Direction
from rapid.errors import DeviceError
from rapid.skills.cell import Cell
from rapid.skills.results import Signature
from rapid.store.evidence import CurrentProfile

__all__ = [
    "UnscrewParams",
    "UnscrewResult",
    "unscrew",
    "wait_for_contact",
    "judge_current",
    "CurrentVerdict",
]


@dataclass(frozen=True)
class UnscrewParams:
    """Thresholds of the current judgement and the unscrew routine's timing.

    start_a: current above which the motor has started (a stopped motor reads ~0 A; the
    in-rush is counted from there). load_a: current above which the socket is turning something, after the start-up in-rush
    (which ends when the current first falls below it, or at `3 * inrush_s`) (the tool's no-load current is
    ~1.2 A; an M6 running torque of ~3 N m draws ~3.5 A). free_a: below it the motor spins free
    (no-load plus the sensor's noise and a cammed-out socket's rattle). inrush_s: start-up samples always ignored.
    min_loaded_s: loaded at least this long before free spin counts as a run-out (10 turns of
    M6 take ~0.8 s; a cam-out collapses in tens of ms). free_s: free spin this long (~4 turns: the running torque fades
    out towards the end of the thread, so a shorter window can stop early) ends the
    routine. search_s: no load for this long: nothing engaged. max_s: the routine's time cap.
    chunk_s: how often the routine looks at the current. duty: the motor's PWM duty.
    contact_window_m: how far below the approach pose the socket may meet something (a head
    missed onto the cover beside it, plus the estimate's error); deeper: nothing is there.
    contact_poll_s / contact_still_s: contact is the TCP still (< 0.1 mm per poll) this long.
    """

    start_a: float = 0.5
    load_a: float = 2.5
    free_a: float = 1.7
    inrush_s: float = 0.03
    min_loaded_s: float = 0.20
    free_s: float = 0.30
    search_s: float = 1.2
    max_s: float = 6.0
    chunk_s: float = 0.02
    duty: float = 1.0
    contact_window_m: float = 0.035
    contact_poll_s: float = 0.01
    contact_still_s: float = 0.05


@dataclass(frozen=True)
class CurrentVerdict:
    """The signature, the profile summary for the evidence, and whether the routine is done."""

    signature: Signature | None
    profile: CurrentProfile | None
    done: bool
    loaded_s: float = 0.0


def judge_current(
    trace: CurrentTrace, t_start_s: float, params: UnscrewParams, *, fault: str | None = None
) -> CurrentVerdict:
    """Judge the samples since `t_start_s` (the motor start) so far."""
    t = trace.t_s - t_start_s
    i = trace.current_a
    if len(t) == 0:
        return CurrentVerdict(None, None, False)
    profile = _profile(t, i, params)
    elapsed = float(t[-1])
    if fault == "STALL":
        return CurrentVerdict(Signature.STALL, profile, True)
    m = t >= _inrush_end(t, i, params)
    if not np.any(m):
        return CurrentVerdict(None, profile, False)
    tt, ii = t[m], i[m]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else params.chunk_s
    engaged = bool((ii > params.load_a).any())
    loaded = ii > params.free_a
    loaded_s = float(loaded.sum() * dt)
    if not engaged:
        if elapsed >= params.search_s:
            return CurrentVerdict(Signature.NO_ENGAGEMENT, profile, True)
        return CurrentVerdict(None, profile, False, 0.0)
    last_loaded = float(tt[np.flatnonzero(loaded)[-1]])
    free_for = elapsed - last_loaded
    if free_for >= params.free_s:
        sig = Signature.REMOVED if loaded_s >= params.min_loaded_s else Signature.CAM_OUT
        return CurrentVerdict(sig, profile, True, loaded_s)
    if elapsed >= params.max_s:
        return CurrentVerdict(Signature.INCOMPLETE, profile, True, loaded_s)
    return CurrentVerdict(None, profile, False, loaded_s)


def _inrush_end(t: np.ndarray, i: np.ndarray, params: UnscrewParams) -> float:
    """When the start-up in-rush is over: the first time the current falls below `load_a`
    after `inrush_s` (a socket loaded from the start never falls: then `3 * inrush_s`), counted
    from the motor's start as the samples show it (the first above `start_a`), not from the
    command: a board that starts the motor late (a loaded host) would otherwise have its in-rush
    read as a load."""
    on = np.flatnonzero(i > params.start_a)
    t_on = float(t[on[0]]) if len(on) else 0.0
    late = np.flatnonzero((t >= t_on + params.inrush_s) & (i < params.load_a))
    if len(late):
        return float(min(t[late[0]], t_on + 3 * params.inrush_s))
    return t_on + 3 * params.inrush_s


def _profile(t: np.ndarray, i: np.ndarray, params: UnscrewParams) -> CurrentProfile:
    m = t >= _inrush_end(t, i, params)
    ii = i[m] if np.any(m) else i
    n = len(ii)
    tail = ii[max(0, n - max(1, n // 10)) :]
    peak = float(ii.max())
    final = float(tail.mean())
    loaded = ii > params.free_a
    dt = float(np.median(np.diff(t))) if len(t) > 1 else params.chunk_s
    loaded_s = float(loaded.sum() * dt)
    breakaway = bool(peak > params.load_a and loaded_s >= params.min_loaded_s)
    return CurrentProfile(
        samples=int(len(i)),
        duration_s=max(float(t[-1] - t[0]), 1e-3),
        peak_a=peak,
        mean_a=min(float(ii.mean()), peak),
        final_a=min(final, peak),
        breakaway=breakaway,
        free_spin=bool(final < params.free_a),
    )


@dataclass(frozen=True)
class UnscrewResult:
    """What one run of the routine measured.

    signature: the outcome (see the module docstring); profile: the current profile's summary for
    the evidence (None when the motor never ran); loaded_s: how long the socket was loaded [s];
    contact_depth_m: where the socket met something below the approach pose [m] (None: nothing
    within the window); T_world_contact: the TCP at contact (None without); rise_m: how far the
    TCP rose from the contact while the motor ran [m]; fault: the board's fault at the end (it
    was reset); current: the samples since the motor start; events: what happened, in order.
    """

    signature: Signature
    profile: CurrentProfile | None
    loaded_s: float = 0.0
    contact_depth_m: float | None = None
    T_world_contact: np.ndarray | None = None
    rise_m: float = 0.0
    fault: str | None = None
    current: CurrentTrace | None = None
    events: list[str] = field(default_factory=list)

    @property
    def peak_a(self) -> float:
        return 0.0 if self.profile is None else self.profile.peak_a

    @property
    def duration_s(self) -> float:
        """The motor's run as the profile saw it [s] (0 when it never ran)."""
        return 0.0 if self.profile is None else self.profile.duration_s

    @property
    def detail(self) -> str:
        if self.profile is None:
            return "no contact under the socket: the motor did not run"
        return f"loaded {self.loaded_s:.2f} s, peak {self.profile.peak_a:.1f} A"


def _depth(T_above: np.ndarray, T: np.ndarray) -> float:
    """How far `T` lies below `T_above` along the approach axis (T_above's z) [m]."""
    return float(T_above[:3, 2] @ (T[:3, 3] - T_above[:3, 3]))


def _seated(
    trace: CurrentTrace, t_start_s: float, params: UnscrewParams, min_samples: int = 3
) -> bool:
    """The socket has seated: after the start-up in-rush, the current has been above the load
    level for `min_samples` samples (6 ms at the board's 500 Hz: the wind-up to break-away takes
    tens of ms, so the motor stops on a seated socket before the fastener turns)."""
    t = trace.t_s - t_start_s
    i = trace.current_a
    if len(t) == 0:
        return False
    m = t >= _inrush_end(t, i, params)
    return int(np.count_nonzero(i[m] > params.load_a)) >= min_samples


def wait_for_contact(
    arm, T_above: np.ndarray, params: UnscrewParams, speed_m_s: float
) -> float | None:
    """Depth below the approach pose where the TCP stopped descending, or None when it went
    beyond `contact_window_m` (nothing there) or never settled (wall-clock polling: the arm's
    own motion, whatever the cell's clock)."""
    deadline = time.monotonic() + 3.0 * params.contact_window_m / speed_m_s + 1.0
    still_since = None
    last = _depth(T_above, arm.T_world_tcp())
    while time.monotonic() < deadline:
        time.sleep(params.contact_poll_s)
        depth = _depth(T_above, arm.T_world_tcp())
        if depth > params.contact_window_m:
            return None
        if abs(depth - last) < 1e-4:
            still_since = still_since or time.monotonic()
            if time.monotonic() - still_since >= params.contact_still_s:
                return depth
        else:
            still_since = None
        last = depth
    return None


def unscrew(
    cell: Cell,
    T_world_above: np.ndarray,
    *,
    params: UnscrewParams | None = None,
    force_n: float | None = None,
    approach_speed_m_s: float = 0.10,
    descent_speed_m_s: float | None = None,
    retract_m: float = 0.05,
    retract_speed_m_s: float = 0.25,
    T_retract: np.ndarray | None = None,
    checkpoint: Callable[[], None] | None = None,
    on_seated: Callable[[], None] | None = None,
) -> UnscrewResult:
    """Back a fastener out with the arm in force mode (see the module docstring).

    T_world_above: the TCP's approach pose above the fastener (z into it) in `world`; force_n:
    the down-force (default `spec.safety.contact_force_n`); approach_speed_m_s: the straight line
    to the approach pose; descent_speed_m_s: the force-mode descent's speed the wait for contact
    allows for (None: the approach's); T_retract: where the retract ends (the hover the
    approach came from, whose line the task's checks covered), else retract_m: how far the TCP backs off
    along its z at the end (from the approach pose instead when that would leave the envelope);
    checkpoint: called once the approach pose is reached (the run control's pause / stop);
    on_seated: called once, the motor stopped, when the socket first seats (it must leave the
    socket back on the seat in force mode). Targets, force and the arm's capabilities are checked
    before any motion (`WorkspaceViolation`, `DeviceError` naming the capability)."""
    arm, nut, spec = cell.arm, cell.nutrunner, cell.spec
    p = params or UnscrewParams()
    force = limits.check_force(spec, spec.safety.contact_force_n if force_n is None else force_n)
    T_above = limits.check_tcp_target(spec, T_world_above)
    if T_retract is not None:
        T_retract = limits.check_tcp_target(spec, T_retract)
    for capability, declared in (
        ("linear_moves", arm.supports_linear_moves),
        ("force_mode", arm.supports_force_mode),
    ):
        if not declared:
            raise DeviceError(
                f"the unscrew routine needs the arm capability '{capability}', which "
                f"{type(arm).__name__} does not declare"
            )
    events: list[str] = []
    cell.move_linear(T_above, approach_speed_m_s, label="approach")
    events.append("approached")
    if checkpoint is not None:
        checkpoint()
    t_arm = arm.motion_time_s
    arm.start_force_mode(force)
    events.append(f"force mode {force:g} N")
    contact = None
    try:
        contact = wait_for_contact(arm, T_above, p, descent_speed_m_s or approach_speed_m_s)
    finally:
        descent = arm.motion_time_s - t_arm
        cell.clock.add(descent, "motion")  # the approach the arm timed itself
        cell.motion_stats.add_time("force descent", descent)
        if contact is None:
            arm.stop_force_mode()
    if contact is None:
        events += ["no contact", "force mode off"]
        _retract(cell, T_above, retract_m, retract_speed_m_s, T_retract)
        events.append("retracted")
        return UnscrewResult(Signature.NO_ENGAGEMENT, None, events=events)
    T_contact = arm.T_world_tcp()
    events.append(f"contact at {1000 * contact:.1f} mm")
    verdict, trace, rise = None, None, 0.0
    nut.clear_current()
    try:
        nut.run(Direction.loosen(), duty=p.duty)
        events.append(f"nut-runner on at duty {p.duty:g}")
        t_start, waited = None, 0.0
        while True:
            cell.wait(p.chunk_s, "unscrew")
            waited += p.chunk_s
            status = nut.status()
            trace = nut.current()
            if len(trace) == 0:
                if waited > p.max_s + 1.0:
                    raise DeviceError(
                        f"no current samples from the nut-runner in {waited:.1f} s; check its "
                        "UDP stream (devices.nutrunner_udp_port)"
                    )
                continue
            if t_start is None:  # the stream's clock: its first sample after the start
                t_start = float(trace.t_s[0])
            if on_seated is not None and status.fault is None and _seated(trace, t_start, p):
                nut.stop()
                events.append("seated: motor stopped for the caller")
                on_seated()
                on_seated = None
                # the same routine goes on: the run-out follows in the same current trace
                nut.run(Direction.loosen(), duty=p.duty)
                continue
            verdict = judge_current(trace, t_start, p, fault=status.fault)
            if verdict.done:
                break
        rise = contact - _depth(T_above, arm.T_world_tcp())
    finally:
        try:
            nut.stop()
        finally:
            arm.stop_force_mode()
    events.append(f"{verdict.signature.value} after rising {1000 * rise:.1f} mm")
    fault = nut.status().fault
    if fault:
        nut.reset()
        events.append(f"fault {fault} reset")
    _retract(cell, T_above, retract_m, retract_speed_m_s, T_retract)
    events.append("retracted")
    return UnscrewResult(
        verdict.signature,
        verdict.profile,
        verdict.loaded_s,
        contact,
        T_contact,
        rise,
        fault,
        trace,
        events,
    )


def _retract(
    cell: Cell,
    T_above: np.ndarray,
    retract_m: float,
    speed_m_s: float,
    T_retract: np.ndarray | None = None,
) -> None:
    if T_retract is not None:
        # back up the approach's own line: `retract_m` from where a backed-out fastener left
        # the socket would end above the hover, where no check looked (a forearm 4 mm from the
        # tool's body there, in the model)
        cell.move_linear(np.asarray(T_retract, dtype=float), speed_m_s, label="retract")
        return
    T = cell.arm.T_world_tcp()
    T[:3, 3] -= retract_m * T[:3, 2]
    if cell.spec.workspace.violation(T[:3, 3]) is not None:
        T = T_above.copy()
        T[:3, 3] -= retract_m * T_above[:3, 2]
    cell.move_linear(T, speed_m_s, label="retract")
