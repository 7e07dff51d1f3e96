"""`ConsoleState`: what the console shows, kept current by one watcher thread and pushed to pages.

One thread reads the store (its own read-only connection, through `CellRecords`) and the session's
live objects (operator requests, run control, the step under review, the agent's chat, the run's
device recording) every `WATCH_S`; when something changed it rebuilds the affected views once,
as ready-to-send JSON bytes, and wakes every page's event stream. However many clients ask, a
`GET` of a main view costs a lookup, never a store query: 200 concurrent pages cost what one does.

The event log is read incrementally (only the events after the last one seen) and folded into
per-part and per-step aggregates: who removed each part (robot on its first attempt, robot after
retries, or an operator's override), every attempt with its judged signature and its times, the
wall and cell time each step took.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rapid.skills.views import CellRecords

__all__ = ["ConsoleState", "Attempt", "WATCH_S", "who_removed"]

WATCH_S = 0.05
"""How often the watcher looks for changes [s] (a removal shows in the page well within 1 s)."""
MAX_HISTORY = 200
"""Events kept per part for its history."""


_UNSET = object()


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), default=str).encode()


@dataclass
class Attempt:
    """One attempt on a part: `n` (1-based over the console's view), its strategy step, start and
    end (Unix time [s]; `ended_at` None while in progress), the judged `signature` and `outcome`
    (removed, failed, needs_human, pending, ...)."""

    n: int
    part_id: str
    step_id: str
    run_id: int | None
    started_at: float
    strategy: str = ""
    plan_step: str = ""
    ended_at: float | None = None
    signature: str | None = None
    outcome: str | None = None
    reason: str = ""
    profile: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "part_id": self.part_id,
            "step_id": self.step_id,
            "run_id": self.run_id,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
            "strategy": self.strategy,
            "plan_step": self.plan_step,
            "signature": self.signature,
            "outcome": self.outcome,
            "reason": self.reason,
            "profile": self.profile,
        }


def who_removed(attempts: int, by_override: bool) -> str:
    """`operator` (an override), `robot` (first attempt) or `robot_retry`."""
    if by_override:
        return "operator"
    return "robot" if attempts <= 1 else "robot_retry"


@dataclass
class _Fold:
    """The event log folded so far."""

    last_seq: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)
    attempts: list[Attempt] = field(default_factory=list)
    open_attempt: dict[str, Attempt] = field(default_factory=dict)
    tries: dict[str, int] = field(default_factory=dict)
    who: dict[str, str] = field(default_factory=dict)
    history: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    step_wall: dict[str, list[float]] = field(default_factory=dict)
    operator_actions: list[dict[str, Any]] = field(default_factory=list)
    step_events: int = 0  # step.* events folded (confirmations, reviews): the steps' decisions
    run_events: int = 0  # run.* events folded


_OPERATOR_KINDS = ("detection.rejected", "part.added", "part.override", "step.approved",
                   "step.review_declined", "step.confirmed", "step.declined")  # fmt: skip


class ConsoleState:
    """The console's views over `records` (see the module docstring).

    sources: name -> a callable returning a comparable token of something live (operator
    requests, control, review, chat, recording); `store` is the event log's own source. views:
    name -> (a callable building the view's JSON-able value, the sources it depends on): a view
    is rebuilt when one of its sources changed, and only then sent to the pages again.
    """

    def __init__(self, records: CellRecords, *, step_of: dict[str, str]) -> None:
        self.records = records
        self.plan_id = records.plan_id
        self.step_of = dict(step_of)  # part id -> step id (grows with added parts)
        self.fold = _Fold()
        self.sources: dict[str, Callable[[], Any]] = {}
        self.views: dict[str, tuple[Callable[[], Any], frozenset[str]]] = {}
        self.view_versions: dict[str, int] = {}
        self._tokens: dict[str, Any] = {}
        self._bytes: dict[str, bytes] = {}
        self._values: dict[str, Any] = {}
        self.version = 0
        self._lock = threading.Lock()
        self._refresh_lock = threading.Lock()
        self._subscribers: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dirty_parts: set[str] | None = None  # None: every part (read them all)
        self.error: str | None = None

    # ---- reading ------------------------------------------------------------------------------
    def bytes_of(self, view: str) -> bytes:
        with self._lock:
            return self._bytes[view]

    def changed_since(self, seen: dict[str, int]) -> list[tuple[str, bytes]]:
        """The views rebuilt since the versions in `seen` (updated in place), with their bytes."""
        with self._lock:
            out = []
            for name, version in self.view_versions.items():
                if version > seen.get(name, 0):
                    seen[name] = version
                    out.append((name, self._bytes[name]))
            return out

    def value_of(self, view: str) -> Any:
        with self._lock:
            return self._values[view]

    def events_after(
        self,
        since: int,
        limit: int,
        *,
        run_id: int | None = None,
        plan_id: str | None = None,
        kind: str | None = None,
        part_id: str | None = None,
    ) -> list[dict[str, Any]]:
        """Folded events after seq `since`, oldest first, at most `limit`, filtered."""
        with self._lock:
            events = self.fold.events
            lo, hi = 0, len(events)
            while lo < hi:  # seqs grow strictly: bisect
                mid = (lo + hi) // 2
                if events[mid]["seq"] <= since:
                    lo = mid + 1
                else:
                    hi = mid
            out = []
            for e in events[lo:]:
                if run_id is not None and e["run_id"] != run_id:
                    continue
                if plan_id is not None and e["plan_id"] != plan_id:
                    continue
                if kind is not None and not (
                    e["kind"] == kind or (kind.endswith(".") and e["kind"].startswith(kind))
                ):
                    continue
                if part_id is not None and e["part_id"] != part_id:
                    continue
                out.append(e)
                if len(out) >= limit:
                    break
            return out

    def latest_events(self, limit: int, **filters: Any) -> list[dict[str, Any]]:
        """The latest `limit` folded events matching `filters`, oldest first."""
        if all(v is None for v in filters.values()):
            with self._lock:
                return self.fold.events[-limit:]
        with self._lock:
            n = len(self.fold.events)
        everything = self.events_after(0, n + 1, **filters)
        return everything[-limit:]

    def part_detail(self, part_id: str) -> dict[str, Any]:
        with self._lock:
            return {
                "history": list(self.fold.history.get(part_id, [])),
                "attempts": [a.as_dict() for a in self.fold.attempts if a.part_id == part_id],
                "who": self.fold.who.get(part_id),
            }

    def attempts(self) -> list[Attempt]:
        with self._lock:
            return list(self.fold.attempts)

    # ---- the watcher --------------------------------------------------------------------------
    def start(self) -> None:
        self.refresh(force=True)
        self._thread = threading.Thread(target=self._watch, name="rapid-console-state", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def _watch(self) -> None:
        while not self._stop.wait(WATCH_S):
            try:
                self.refresh()
                self.error = None
            except Exception as exc:  # noqa: BLE001 - shown in the page; the watcher goes on
                self.error = f"{type(exc).__name__}: {exc}"

    def refresh(self, *, force: bool = False) -> bool:
        """Read what changed; rebuild the views that depend on it and wake the pages. Returns
        whether anything changed. One refresh at a time (the watcher, and an action that wants
        its effect shown at once)."""
        with self._refresh_lock:
            return self._refresh(force)

    def _refresh(self, force: bool) -> bool:
        changed: set[str] = {"store"} if self._fold_new_events() else set()
        for name, source in self.sources.items():
            token = source()
            if self._tokens.get(name, _UNSET) != token:
                self._tokens[name] = token
                changed.add(name)
        todo = [n for n, (_, deps) in self.views.items() if force or deps & changed]
        if not todo:
            return False
        built = {name: self.views[name][0]() for name in todo}
        encoded = {name: _dumps(v) for name, v in built.items()}
        with self._lock:
            self._values.update(built)
            self._bytes.update(encoded)
            self.version += 1
            for name in todo:
                self.view_versions[name] = self.version
            subscribers = list(self._subscribers)
        for loop, ev in subscribers:
            with contextlib.suppress(RuntimeError):  # that loop closed: the server is going away
                loop.call_soon_threadsafe(ev.set)
        return True

    def _fold_new_events(self) -> bool:
        last = self.records.last_event_seq()
        if last <= self.fold.last_seq:
            return False
        new = self.records.events(since_seq=self.fold.last_seq, limit=10_000)
        with self._lock:
            for e in new:
                self._fold_one(e.as_dict())
        return True

    def _fold_one(self, e: dict[str, Any]) -> None:
        f = self.fold
        f.last_seq = max(f.last_seq, e["seq"])
        f.events.append(e)
        if e["plan_id"] not in (None, self.plan_id):
            return
        kind, pid, data = e["kind"], e["part_id"], e["data"]
        if kind == "part.added" and pid is not None:
            self.step_of[pid] = str(data.get("step_id", ""))
        if kind == "part.added" or kind.startswith("plan."):
            self._dirty_parts = None  # a new part, a new plan: read them all, in plan order
        elif pid is not None and self._dirty_parts is not None:
            self._dirty_parts.add(pid)
        if pid is not None:
            hist = f.history.setdefault(pid, [])
            hist.append(e)
            del hist[:-MAX_HISTORY]
            step = self.step_of.get(pid)
            if step is not None and kind.startswith("part.") and kind != "part.registered":
                span = f.step_wall.setdefault(step, [e["ts"], e["ts"]])
                span[0], span[1] = min(span[0], e["ts"]), max(span[1], e["ts"])
        if kind.startswith("step."):
            f.step_events += 1
        elif kind.startswith("run."):
            f.run_events += 1
        if kind in _OPERATOR_KINDS and (kind != "part.override" or e["actor"]):
            f.operator_actions.append(e)
        if kind == "part.attempt_started" and pid is not None:
            f.tries[pid] = f.tries.get(pid, 0) + 1
            a = Attempt(
                len(f.attempts) + 1,
                pid,
                self.step_of.get(pid, ""),
                e["run_id"],
                e["ts"],
                strategy=str(data.get("strategy", "")),
                plan_step=str(data.get("step", "")),
            )
            f.attempts.append(a)
            f.open_attempt[pid] = a
        elif kind in ("part.removed", "part.outcome", "part.attempt_interrupted") and pid:
            a = f.open_attempt.pop(pid, None)
            if kind == "part.removed":
                f.who[pid] = who_removed(f.tries.get(pid, 0), False)
            if a is not None:
                a.ended_at = e["ts"]
                if kind == "part.removed":
                    a.signature, a.outcome = "removed", "removed"
                    evidence = data.get("evidence") or {}
                    a.profile = evidence.get("current_profile")
                elif kind == "part.outcome":
                    a.signature = data.get("signature") or a.signature
                    a.outcome = str(data.get("to", data.get("state", "")))
                    a.reason = str(data.get("reason", ""))
                else:
                    a.outcome, a.signature = "interrupted", a.signature or "interrupted"
            elif kind == "part.outcome" and data.get("to") == "needs_human":
                pass  # the hand-over after the last attempt: the attempt is closed already
        elif kind == "part.override" and pid:
            if data.get("to") == "removed":
                f.who[pid] = "operator"
            elif f.who.get(pid) and data.get("to") != "removed":
                f.who.pop(pid, None)

    def take_dirty_parts(self) -> set[str] | None:
        """The parts whose events came since the last call (None: all of them); the parts view
        re-reads only those."""
        with self._lock:
            dirty, self._dirty_parts = self._dirty_parts, set()
            return dirty

    # ---- pushing ------------------------------------------------------------------------------
    def subscribe(self) -> asyncio.Event:
        """An event set on every change (for one page's stream, in the running loop)."""
        ev = asyncio.Event()
        with self._lock:
            self._subscribers.add((asyncio.get_running_loop(), ev))
        return ev

    def unsubscribe(self, ev: asyncio.Event) -> None:
        with self._lock:
            self._subscribers = {(lp, e) for lp, e in self._subscribers if e is not ev}

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subscribers)

    def step_times(self) -> dict[str, dict[str, float | None]]:
        """Per step: the wall time between its parts' first and last recorded event [s]."""
        with self._lock:
            return {
                step: {"wall_s": round(span[1] - span[0], 3), "first_at": span[0]}
                for step, span in self.fold.step_wall.items()
            }


def read_report(report_dir: Path | None) -> dict[str, Any] | None:
    """The job's `report.json` in `report_dir` (None: no report there yet, or unreadable)."""
    if report_dir is None:
        return None
    path = report_dir / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def now() -> float:
    return time.time()
