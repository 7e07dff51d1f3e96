"""`WebOperator`: the operator channel of the web console.

The cell's thread calls `request(instruction)` and blocks; the request shows in the console until a
person answers it there (`answer`), the run is stopped, or `timeout_s` passes (an empty answer:
declined). Thread-safe: the console's HTTP threads answer, the cell's thread waits.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field

from rapid import bounds
from rapid.errors import ValidationError
from rapid.skills.control import RunControl
from rapid.skills.operator import YES_ANSWERS, OperatorChannel
from rapid.skills.safety import MAX_OPERATOR_NAME_CHARS

__all__ = ["WebOperator", "OperatorRequest", "MAX_ANSWER_CHARS", "MAX_ANSWERED_KEPT"]

MAX_ANSWER_CHARS = 500
MAX_ANSWERED_KEPT = 50


@dataclass
class OperatorRequest:
    """One open request: `id` (unique per operator), the instruction and when it was asked;
    `confirmation`: a yes / no question whose yes is recorded under the answerer's name (a
    hazardous step's confirmation), not a task."""

    id: int
    instruction: str
    asked_at: float
    confirmation: bool = False
    answer: str | None = None
    answered_by: str | None = None
    _done: threading.Event = field(default_factory=threading.Event, repr=False)

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "instruction": self.instruction,
            "asked_at": self.asked_at,
            "confirmation": self.confirmation,
        }


class WebOperator(OperatorChannel):
    """Requests wait for an answer given in the web console.

    Args:
        name: recorded as the actor of what the operator confirms.
        control: when given, a stop of the run releases a waiting request (declined).
        timeout_s: how long a request waits (None: until answered or stopped).
    """

    def __init__(
        self,
        name: str = "console operator",
        *,
        control: RunControl | None = None,
        timeout_s: float | None = None,
    ) -> None:
        self.name = name
        self.control = control
        self.timeout_s = timeout_s
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._open: dict[int, OperatorRequest] = {}
        self.answered: list[OperatorRequest] = []
        """The latest answered requests (at most `MAX_ANSWERED_KEPT`), oldest first; the store's
        event log keeps every one."""

    def request(self, instruction: str) -> str:
        req = self._ask(instruction)
        return "" if req is None else req.answer or ""

    def confirmed_by(self, question: str) -> str | None:
        """Who confirmed (the name given with the answer, else this channel's name); None when
        declined, stopped or timed out."""
        req = self._ask(question, confirmation=True)
        if req is None or (req.answer or "").strip().lower() not in YES_ANSWERS:
            return None
        return req.answered_by or self.name

    def _ask(self, instruction: str, *, confirmation: bool = False) -> OperatorRequest | None:
        """Wait for the answer: the answered request, None when nobody answered."""
        if self.control is not None and self.control.stopped:
            return None  # the run is over: nobody is asked
        req = OperatorRequest(next(self._ids), str(instruction), time.time(), confirmation)
        with self._lock:
            self._open[req.id] = req
        deadline = None if self.timeout_s is None else time.monotonic() + self.timeout_s
        while not req._done.wait(0.1):
            stopped = self.control is not None and self.control.stopped
            if stopped or (deadline is not None and time.monotonic() > deadline):
                break
        with self._lock:  # decided under the lock: an answer either counts or is refused
            self._open.pop(req.id, None)
            if req._done.is_set():
                return req
            req._done.set()  # declined: a late answer gets "no open request"
            return None

    def pending(self) -> list[OperatorRequest]:
        """The requests waiting for an answer, oldest first."""
        with (
            self._lock
        ):  # an answered one is no longer pending, though its asker may not have woken
            return sorted((r for r in self._open.values() if not r._done.is_set()),
                          key=lambda r: r.id)  # fmt: skip

    def answer(self, request_id: int, text: str, operator: str | None = None) -> OperatorRequest:
        """Answer an open request, as `operator` (a person's name, recorded as who confirmed;
        None: this channel's name). `ValidationError` (nothing changes) for an unknown or already
        answered id, an empty or over-long answer, or a blank or over-long name."""
        text = bounds.text(text, "answer", max_chars=MAX_ANSWER_CHARS)
        if operator is not None:
            operator = bounds.text(operator, "operator", max_chars=MAX_OPERATOR_NAME_CHARS)
        with self._lock:
            req = self._open.get(request_id)
            if req is None or req._done.is_set():
                raise ValidationError(f"no open operator request {request_id}", path="id")
            req.answer = text
            req.answered_by = operator
            req._done.set()
            self.answered.append(req)
            del self.answered[:-MAX_ANSWERED_KEPT]
        return req
