"""The post-check's rule: no head in view is evidence of removal only where a head was seen before
the attempt. Where the detector never saw it, the verdict rests on the current, and only a full
run-out counts (`UNSEEN_RUN_OUT_S`): three screws left loosened in their threads, loaded 0.21-0.24 s,
were credited as removed on a pack the detector sees poorly (docs/BENCHMARKS.md, the packs)."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.skills.removal.params import UNSEEN_RUN_OUT_S
from rapid.skills.removal.target import ReferenceView, Target
from rapid.skills.removal.verify import post_check


class _EmptyView:
    """The eye's interface (`available`, `view`) where the camera sees no head: what the
    post-check gets from a detector that does not find this fastener."""

    available = True

    def view(self, target, q=None):
        return None, None, np.zeros(7)


def _target(seen_before: bool) -> Target:
    t = Target("s01.screw01", np.array([1.3, -0.36, 0.97]), "scan")
    if seen_before:
        t.reference = ReferenceView(48.0, 48.0, 0.30, 0.296, np.zeros(7))
    return t


@pytest.mark.parametrize("loaded_s", [0.21, 0.24, UNSEEN_RUN_OUT_S - 0.01])
def test_no_head_never_seen_and_a_short_run_out_is_no_removal(loaded_s):
    check = post_check(_EmptyView(), _target(seen_before=False), loaded_s=loaded_s)
    assert not check.gone and "none was seen there before" in check.detail


def test_no_head_never_seen_after_a_full_run_out_is_a_removal():
    check = post_check(_EmptyView(), _target(seen_before=False), loaded_s=0.54)
    assert check.gone and "full run-out" in check.detail
    assert not post_check(_EmptyView(), _target(seen_before=False)).gone  # no current: no word


@pytest.mark.parametrize("loaded_s", [None, 0.21, 0.8])
def test_a_head_seen_before_and_gone_now_is_a_removal_whatever_the_current(loaded_s):
    check = post_check(_EmptyView(), _target(seen_before=True), loaded_s=loaded_s)
    assert check.gone and check.detail == "no fastener head in view where it was"
