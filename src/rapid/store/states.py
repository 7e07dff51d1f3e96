"""The part state machine.

    pending --begin_attempt--> attempting --mark_removed(evidence)--> removed
                                    |------record_outcome--------> failed | needs_human | skipped
                                    |------record_outcome--------> pending (attempt abandoned)
    failed | needs_human --begin_attempt--> attempting             (a retry)
    pending | failed | needs_human --record_outcome--> skipped | needs_human
    failed | needs_human | skipped --record_outcome--> pending      (reset for a later pass)

`removed` is reached only from `attempting` and only with evidence (`Store.mark_removed`), or by an
operator override (`Store.override`), which may also move a part between any two states (e.g. take
back a removal that a check later disproved). Nothing leaves `removed` except an override, so a
confirmed removal is never attempted again.
"""

from __future__ import annotations

from rapid.errors import EvidenceRequiredError, StateTransitionError
from rapid.plan.models import PartState

__all__ = ["TRANSITIONS", "OUTCOMES", "check_transition"]

P = PartState
TRANSITIONS: dict[PartState, frozenset[PartState]] = {
    P.PENDING: frozenset({P.ATTEMPTING, P.SKIPPED, P.NEEDS_HUMAN}),
    P.ATTEMPTING: frozenset({P.REMOVED, P.FAILED, P.NEEDS_HUMAN, P.SKIPPED, P.PENDING}),
    P.FAILED: frozenset({P.ATTEMPTING, P.NEEDS_HUMAN, P.SKIPPED, P.PENDING}),
    P.NEEDS_HUMAN: frozenset({P.ATTEMPTING, P.SKIPPED, P.PENDING}),
    P.SKIPPED: frozenset({P.PENDING}),
    P.REMOVED: frozenset(),
}
"""Allowed transitions without an override (into `removed` only with evidence)."""

OUTCOMES = frozenset({P.FAILED, P.NEEDS_HUMAN, P.SKIPPED, P.PENDING})
"""States `record_outcome` may set (everything but `attempting`, set by `begin_attempt`, and
`removed`, set by `mark_removed`)."""


def check_transition(part_id: str, current: PartState, target: PartState) -> None:
    """Raise `StateTransitionError` unless `current -> target` is allowed."""
    if target == P.REMOVED and current != P.REMOVED:
        if current != P.ATTEMPTING:
            raise EvidenceRequiredError(
                f"part '{part_id}' is '{current.value}': only an attempted part can be marked "
                "removed, with evidence (begin_attempt first), or use an operator override"
            )
        return
    if target not in TRANSITIONS[current]:
        allowed = sorted(s.value for s in TRANSITIONS[current]) or ["none (operator override only)"]
        raise StateTransitionError(
            f"part '{part_id}': '{current.value}' -> '{target.value}' is not allowed; "
            f"from '{current.value}' it may go to {', '.join(allowed)}"
        )
