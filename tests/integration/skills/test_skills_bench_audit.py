"""`rapid bench removal --audit`: a bench row counts collisions from what the twin arm executed,
with the same figures as the job's report (`rapid.motion.audit.audit_figures`)."""

from __future__ import annotations

import pytest

from rapid.skills.bench import RemovalTrial, removal_trial


@pytest.mark.timeout(900)
def test_a_planned_audited_trial_counts_no_collision_and_a_direct_one_does() -> None:
    planned = removal_trial(RemovalTrial("servo", 0, max_parts=1, motion="planned", audit=True))
    assert planned["removed"] == 1 and planned["false_success"] == 0
    assert planned["audited_motions"] > 10 and planned["audited_samples"] > 500
    assert planned["collisions"] == 0, planned["collision_pairs"]
    assert planned["allowed_samples"] > 0  # the socket on its seated fastener, counted apart

    direct = removal_trial(RemovalTrial("servo", 0, max_parts=1, motion="direct", audit=True))
    assert direct["collisions"] > 0 and direct["collision_pairs"]
    assert sum(direct["collision_pairs"].values()) >= direct["collisions"]
