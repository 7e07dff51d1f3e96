"""The current judgement on synthetic traces (signatures, thresholds, hostile input)."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.devices.interfaces import CurrentTrace
from rapid.skills.results import Signature
from rapid.skills.unscrew import UnscrewParams, judge_current

P = UnscrewParams()


def trace(*segments):
    """segments: (duration_s, current_a) at 500 Hz."""
    i = np.concatenate([np.full(int(d * 500), a, dtype=float) for d, a in segments])
    t = np.arange(len(i)) / 500.0
    return CurrentTrace(t, i, np.arange(len(i)))


def test_empty_trace_is_not_done():
    v = judge_current(CurrentTrace(np.zeros(0), np.zeros(0), np.zeros(0, int)), 0.0, P)
    assert not v.done and v.signature is None


def test_breakaway_run_out_free_spin_is_removal():
    v = judge_current(trace((0.05, 30.0), (0.1, 7.0), (0.6, 3.0), (0.4, 1.2)), 0.0, P)
    assert v.signature == Signature.REMOVED and v.profile.indicates_removal


def test_brief_load_then_free_is_cam_out():
    v = judge_current(trace((0.06, 30.0), (0.05, 5.0), (0.4, 1.3)), 0.0, P)
    assert v.signature == Signature.CAM_OUT and not v.profile.breakaway


def test_never_loaded_is_no_engagement_only_after_the_search_window():
    assert not judge_current(trace((0.06, 30.0), (0.5, 1.2)), 0.0, P).done
    v = judge_current(trace((0.06, 30.0), (1.3, 1.2)), 0.0, P)
    assert v.signature == Signature.NO_ENGAGEMENT


def test_stall_fault_wins():
    v = judge_current(trace((0.3, 40.0)), 0.0, P, fault="STALL")
    assert v.signature == Signature.STALL and v.done


def test_still_loaded_at_the_cap_is_incomplete():
    v = judge_current(trace((0.06, 30.0), (6.1, 3.0)), 0.0, P)
    assert v.signature == Signature.INCOMPLETE


@pytest.mark.parametrize("start", [0.0, 100.0])
def test_time_base_is_relative_to_the_start(start):
    tr = trace((0.05, 30.0), (0.1, 7.0), (0.6, 3.0), (0.4, 1.2))
    shifted = CurrentTrace(tr.t_s + start, tr.current_a, tr.seq)
    assert judge_current(shifted, start, P).signature == Signature.REMOVED


def test_the_in_rush_counts_from_the_motors_start_not_from_the_command():
    # a board that starts the motor 60 ms after the command (a loaded host): its in-rush is no load
    late = trace((0.06, 0.0), (0.06, 30.0), (1.3, 1.2))
    assert judge_current(late, 0.0, P).signature == Signature.NO_ENGAGEMENT
    late_removal = trace((0.06, 0.0), (0.05, 30.0), (0.1, 7.0), (0.6, 3.0), (0.4, 1.2))
    assert judge_current(late_removal, 0.0, P).signature == Signature.REMOVED
