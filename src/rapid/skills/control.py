"""Run control: pause / resume / stop, shared by the session, the skills and the executor.

Skills call `checkpoint()` between motions: it blocks while paused and raises `StopRequested` once
stopped. `stop()` also calls the registered halt hooks (the devices' `stop()`), so a motion in
progress ends at once.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

from rapid.errors import RapidError

__all__ = ["RunControl", "StopRequested"]


class StopRequested(RapidError):
    """The run was stopped by the operator (or the agent); nothing more is attempted."""


class RunControl:
    """Thread-safe pause / resume / stop flags."""

    def __init__(self) -> None:
        self._running = threading.Event()
        self._running.set()
        self._stopped = threading.Event()
        self._halt_hooks: list[Callable[[], None]] = []
        self.on_change: list[Callable[[str], None]] = []

    @property
    def paused(self) -> bool:
        return not self._running.is_set() and not self._stopped.is_set()

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    def add_halt_hook(self, fn: Callable[[], None]) -> None:
        self._halt_hooks.append(fn)

    def pause(self) -> None:
        self._running.clear()
        self._notify("paused")

    def resume(self) -> None:
        self._running.set()
        self._notify("running")

    def stop(self) -> None:
        self._stopped.set()
        self._running.set()  # wake a paused checkpoint so it can raise
        for fn in self._halt_hooks:
            with contextlib.suppress(Exception):
                fn()
        self._notify("stopped")

    def reset(self) -> None:
        """Clear a stop (a new run); a pause stays in force."""
        self._stopped.clear()

    def checkpoint(self, timeout_s: float | None = None) -> None:
        """Block while paused (up to `timeout_s`), raise `StopRequested` when stopped."""
        if self._stopped.is_set():
            raise StopRequested("the run was stopped")
        self._running.wait(timeout_s)
        if self._stopped.is_set():
            raise StopRequested("the run was stopped")

    def _notify(self, what: str) -> None:
        for fn in self.on_change:
            with contextlib.suppress(Exception):
                fn(what)
