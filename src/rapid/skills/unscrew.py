"""Reading the nut-runner's current: what happened to the fastener (`judge_current`).

The profile of a fastener backing out (the research's evidence): an in-rush at start, a rise on
engagement, the break-away peak, the run-out over the thread, then low steady free spin. The other
signatures: never loaded (the socket did not seat: `no_engagement`), loaded briefly and collapsed
before any run-out (`cam_out`), at the stall level or the board's `STALL` latch (`stall`), still
loaded when time ran out (`incomplete`).

Units: A, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapid.devices.interfaces import CurrentTrace
from rapid.skills.results import Signature
from rapid.store.evidence import CurrentProfile

__all__ = ["UnscrewParams", "judge_current", "CurrentVerdict"]


@dataclass(frozen=True)
class UnscrewParams:
    """Thresholds of the current judgement and the unscrew routine's timing.

    load_a: current above which the socket is turning something, after the start-up in-rush
    (which ends when the current first falls below it, or at `3 * inrush_s`) (the tool's no-load current is
    ~1.2 A; an M6 running torque of ~3 N m draws ~3.5 A). free_a: below it the motor spins free
    (no-load plus the sensor's noise and a cammed-out socket's rattle). inrush_s: start-up samples always ignored.
    min_loaded_s: loaded at least this long before free spin counts as a run-out (10 turns of
    M6 take ~0.8 s; a cam-out collapses in tens of ms). free_s: free spin this long (~4 turns: the running torque fades
    out towards the end of the thread, so a shorter window can stop early) ends the
    routine. search_s: no load for this long: nothing engaged. max_s: the routine's time cap.
    chunk_s: how often the routine looks at the current.
    """

    load_a: float = 2.5
    free_a: float = 1.7
    inrush_s: float = 0.03
    min_loaded_s: float = 0.20
    free_s: float = 0.30
    search_s: float = 1.2
    max_s: float = 6.0
    chunk_s: float = 0.02
    duty: float = 1.0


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
    after `inrush_s` (a socket loaded from the start never falls: then `3 * inrush_s`)."""
    late = np.flatnonzero((t >= params.inrush_s) & (i < params.load_a))
    if len(late):
        return float(min(t[late[0]], 3 * params.inrush_s))
    return 3 * params.inrush_s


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
