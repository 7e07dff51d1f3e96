"""Fault plans for the device simulators.

A `FaultPlan` holds one-shot (or n-shot) faults; the simulators consume them as they happen:

- `drop`: the connection is closed instead of answering (the command is not executed).
- `delay`: the command is executed, its reply sent `delay_s` late.
- `malformed`: the command is executed, its reply replaced by garbage bytes
  (for the nut-runner stream: one datagram replaced by garbage).
- `stall`: the motor stalls (gantry: the carriage stops following after `after_m` more metres and
  the controller latches `STALL`; nut-runner: the motor jams, current rises to the stall current).
- `encoder`: the gantry's encoder signal is lost (after `after_m` more metres of the next move, or
  at once when idle); the controller stops and latches `ENCODER`.
- `jump`: the gantry's encoder reading jumps by `jump_m` (default 50 mm) without the carriage
  moving (a glitch on the encoder line), at the next command while a move runs or the next `MOVE`;
  the drive's following-error check stops the axis at once and latches `ENCODER`.

A stall armed while a move runs applies to that move (the carriage stops following `after_m`
later), else to the next one. A disconnect (a cable pull) is no plan entry: `server.drop_all()`
closes every connection at once (docs/protocols/faults.md lists every fault and what the job does).

`command` restricts a protocol fault to one command word (e.g. `"STATUS"`); None matches any.
A plan is thread-safe and can be armed while a simulator runs (`server.faults.add(...)`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

from rapid.errors import ValidationError

__all__ = ["FaultKind", "Fault", "FaultPlan", "parse_fault"]


class FaultKind(StrEnum):
    DROP = "drop"
    DELAY = "delay"
    MALFORMED = "malformed"
    STALL = "stall"
    ENCODER = "encoder"
    JUMP = "jump"


PROTOCOL_FAULTS = (FaultKind.DROP, FaultKind.DELAY, FaultKind.MALFORMED)
MAX_DELAY_S = 600.0
"""The longest reply delay a fault holds [s] (a thread waits it out)."""
MAX_DISTANCE_M = 100.0
"""The largest `after_m` / `jump_m` [m]."""
MAX_COUNT = 1_000_000


@dataclass
class Fault:
    kind: FaultKind
    command: str | None = None
    count: int = 1
    delay_s: float = 0.0
    after_m: float = 0.0
    jump_m: float = 0.05

    def __post_init__(self) -> None:
        try:
            self.kind = FaultKind(self.kind)
        except ValueError:
            kinds = ", ".join(k.value for k in FaultKind)
            raise ValidationError(f"unknown fault {self.kind!r} (one of {kinds})", "kind") from None
        if self.count < 1:
            raise ValidationError(f"count must be >= 1, got {self.count}", "count")
        for name in ("delay_s", "after_m", "jump_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValidationError(f"must be a number, got {value!r}", name)
            if not math.isfinite(value):
                raise ValidationError(f"must be finite, got {value!r}", name)
        if self.delay_s < 0 or self.after_m < 0:
            raise ValidationError("delay_s and after_m must be >= 0", "delay_s")
        for name, hi in (("delay_s", MAX_DELAY_S), ("after_m", MAX_DISTANCE_M)):
            if getattr(self, name) > hi:
                raise ValidationError(f"must be at most {hi:g}, got {getattr(self, name)!r}", name)
        if abs(self.jump_m) > MAX_DISTANCE_M:
            raise ValidationError(f"must be within +-{MAX_DISTANCE_M:g} m", "jump_m")
        if self.count > MAX_COUNT:
            raise ValidationError(f"must be at most {MAX_COUNT}, got {self.count}", "count")
        if self.jump_m == 0:
            raise ValidationError("must not be 0 (an encoder jump moves the reading)", "jump_m")
        if self.command is not None:
            self.command = self.command.upper()


class FaultPlan:
    """A thread-safe list of pending faults."""

    def __init__(self, faults: list[Fault] | tuple[Fault, ...] = ()) -> None:
        self._lock = threading.Lock()
        self._faults: list[Fault] = list(faults)
        self.fired: list[tuple[FaultKind, str | None]] = []

    def add(self, kind: FaultKind | str, command: str | None = None, **kw) -> Fault:
        return self.put(Fault(kind, command, **kw))  # type: ignore[arg-type]

    def put(self, fault: Fault) -> Fault:
        with self._lock:
            self._faults.append(fault)
        return fault

    def clear(self) -> None:
        with self._lock:
            self._faults.clear()

    def pending(self) -> list[Fault]:
        with self._lock:
            return list(self._faults)

    def take(
        self,
        kinds: tuple[FaultKind, ...],
        command: str | None = None,
        when: Callable[[Fault], bool] | None = None,
    ) -> Fault | None:
        """Consume and return the first pending fault of one of `kinds` matching `command` (and
        `when(fault)`, if given)."""
        with self._lock:
            for fault in self._faults:
                if (
                    fault.kind in kinds
                    and (fault.command is None or fault.command == command)
                    and (when is None or when(fault))
                ):
                    fault.count -= 1
                    if fault.count <= 0:
                        self._faults.remove(fault)
                    self.fired.append((fault.kind, command))
                    return fault
        return None


def parse_fault(text: str) -> Fault:
    """`KIND[@COMMAND][xCOUNT][:VALUE]`, e.g. `drop@STATUS`, `delay@PING:0.5`, `stall:0.2`,
    `malformed x3`, `jump:0.02`. VALUE is `delay_s` for `delay`, `jump_m` for `jump`, `after_m`
    for `stall`/`encoder`."""
    spec = text.replace(" ", "")
    value = None
    if ":" in spec:
        spec, _, raw = spec.partition(":")
        try:
            value = float(raw)
        except ValueError:
            raise ValidationError(f"fault value {raw!r} is not a number", "fault") from None
    count = 1
    if "x" in spec.split("@")[-1]:
        head, _, raw = spec.rpartition("x")
        if raw.isdigit():
            spec, count = head, int(raw)
    kind, _, command = spec.partition("@")
    kw: dict = {"count": count}
    if value is not None:
        kw[{"delay": "delay_s", "jump": "jump_m"}.get(kind, "after_m")] = value
    return Fault(kind, command or None, **kw)  # type: ignore[arg-type]
