"""`Store`: the embedded SQLite store of plans, parts, runs, detections and the event log.

    from rapid.store import Store, Evidence
    with Store.open("out/rapid.sqlite") as store:
        plan_id = store.import_plan(plan)                      # one transaction, all or nothing
        for sp in store.parts(step="s02", state="pending"):    # query by step / label / state
            store.begin_attempt(sp.id, run_id=run)             # pending|failed|needs_human -> attempting
            store.mark_removed(sp.id, evidence)                # attempting -> removed, evidence only
            # or store.record_outcome(sp.id, "failed", reason="no breakaway")
        store.override("s02.nut03", "removed", operator="ana", reason="removed by hand")
        plan_now = store.export_plan(plan_id)                  # the plan with current states

Guarantees:
- SQLite in WAL mode with foreign keys on; concurrent readers never block the writer. Each write is
  one `BEGIN IMMEDIATE` transaction; a process killed at any instant leaves every committed write
  and no partial one (`synchronous=FULL` by default also survives power loss).
- The event log is append-only (triggers refuse UPDATE / DELETE); every state change, import,
  registration, run and override appends an event in the same transaction as the change.
- A part becomes `removed` only through `mark_removed` with `Evidence`, or through `override`, a
  separate action that records the operator's name and reason (`EvidenceRequiredError` otherwise).
- Methods taking `plan_id=None` use the store's only plan and refuse to guess when there are several.

A `Store` object may be shared between threads (calls are serialised); each process opens its own.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pydantic

from rapid.errors import (
    EvidenceRequiredError,
    PlanError,
    StateTransitionError,
    StoreError,
    ValidationError,
)
from rapid.geometry import Pose
from rapid.plan.io import format_path, plan_from_dict
from rapid.plan.models import Part, PartSource, PartState, Plan
from rapid.store.evidence import Evidence
from rapid.store.records import (
    EVENT_KIND_PATTERN,
    DetectionRecord,
    Event,
    Run,
    RunStatus,
    StoredDetection,
    StoredPart,
)
from rapid.store.schema import DDL, SCHEMA_VERSION
from rapid.store.states import OUTCOMES, check_transition

__all__ = ["Store", "DEFAULT_STORE_PATH"]

DEFAULT_STORE_PATH = "out/rapid.sqlite"
"""Where the CLI keeps its store unless `--db` or `RAPID_STORE` says otherwise."""

_PART_COLUMNS = "plan_id, id, step_id, position, label, kind, state, pose, source, confidence, doc, attempts, updated_at"
_PART_DOC_EXCLUDE = {"id", "label", "kind", "state", "is_removed", "pose", "source", "confidence"}


def _dumps(value: Any, what: str) -> str:
    try:
        return json.dumps(value, allow_nan=False, separators=(",", ":"), sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ValidationError(
            f"{what} must be JSON-serialisable with finite numbers: {exc}"
        ) from None


def _text(value: str | None, what: str, *, required: bool = False, max_len: int = 2000) -> str:
    v = (value or "").strip()
    if required and not v:
        raise ValidationError(f"{what} is required and must not be blank", path=what)
    if len(v) > max_len:
        raise ValidationError(f"{what} is longer than {max_len} characters", path=what)
    return v


class Store:
    """The store at `path` (created with its schema when new). Use as a context manager."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        readonly: bool = False,
        timeout_s: float = 10.0,
        synchronous: str = "FULL",
    ) -> None:
        if synchronous not in ("FULL", "NORMAL", "EXTRA"):
            raise ValidationError(f"synchronous must be FULL, NORMAL or EXTRA, got {synchronous!r}")
        self._path = Path(path)
        self._readonly = readonly
        self._lock = threading.RLock()
        if readonly:
            if not self._path.exists():
                raise StoreError(f"{self._path}: no store there")
            uri = f"file:{self._path.resolve()}?mode=ro"
            conn = sqlite3.connect(uri, uri=True, timeout=timeout_s, check_same_thread=False)
        else:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            conn = sqlite3.connect(
                self._path, timeout=timeout_s, isolation_level=None, check_same_thread=False
            )
        conn.isolation_level = None
        self._conn: sqlite3.Connection | None = conn
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
            conn.execute("PRAGMA foreign_keys = ON")
            if not readonly:
                mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                if str(mode).lower() != "wal":
                    raise StoreError(f"{self._path}: cannot switch to WAL mode (got {mode})")
                conn.execute(f"PRAGMA synchronous = {synchronous}")
                self._init_schema()
            else:
                self._check_version()
        except sqlite3.DatabaseError as exc:
            conn.close()
            self._conn = None
            raise StoreError(f"{self._path}: not a usable store: {exc}") from None
        except BaseException:
            conn.close()
            self._conn = None
            raise

    # ---- lifecycle ----------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike[str], **kwargs: Any) -> Store:
        """Open (or create) the store at `path`; the same as `Store(path, ...)`."""
        return cls(path, **kwargs)

    @property
    def path(self) -> Path:
        return self._path

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _c(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError(f"{self._path}: the store is closed; open it again")
        return self._conn

    def _init_schema(self) -> None:
        c = self._c()
        # DDL is idempotent (IF NOT EXISTS); BEGIN IMMEDIATE serialises processes creating it.
        c.executescript("BEGIN IMMEDIATE;" + DDL + "COMMIT;")
        with self._tx() as tx:
            row = tx.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                tx.execute(
                    "INSERT INTO meta(key, value) VALUES ('schema_version', ?)",
                    (str(SCHEMA_VERSION),),
                )
            elif row[0] != str(SCHEMA_VERSION):
                raise StoreError(
                    f"{self._path}: schema version {row[0]}, this RAPID reads {SCHEMA_VERSION}"
                )

    def _check_version(self) -> None:
        try:
            row = self._c().execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.OperationalError:
            row = None
        if row is None or row[0] != str(SCHEMA_VERSION):
            raise StoreError(f"{self._path}: not a RAPID store of schema version {SCHEMA_VERSION}")

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: all of it commits, or none of it."""
        if self._readonly:
            raise StoreError(f"{self._path}: opened read-only")
        with self._lock:
            c = self._c()
            c.execute("BEGIN IMMEDIATE")
            try:
                yield c
            except BaseException:
                if c.in_transaction:
                    c.execute("ROLLBACK")
                raise
            else:
                c.execute("COMMIT")

    def _read(self, sql: str, args: Sequence[Any] = ()) -> list[sqlite3.Row | tuple]:
        with self._lock:
            return self._c().execute(sql, tuple(args)).fetchall()

    # ---- events -------------------------------------------------------------------------------
    def _event(
        self,
        c: sqlite3.Connection,
        kind: str,
        data: dict[str, Any] | None = None,
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        part_id: str | None = None,
        actor: str = "",
    ) -> int:
        if not isinstance(kind, str) or not EVENT_KIND_PATTERN.match(kind) or len(kind) > 100:
            raise ValidationError(
                f"event kind {kind!r} must be a dotted lower-case name like 'part.removed'",
                path="kind",
            )
        if data is not None and not isinstance(data, dict):
            raise ValidationError("event data must be a JSON object", path="data")
        cur = c.execute(
            "INSERT INTO events(ts, kind, plan_id, run_id, part_id, actor, data) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)",
            (
                time.time(),
                kind,
                plan_id,
                run_id,
                part_id,
                _text(actor, "actor", max_len=200),
                _dumps(data or {}, "event data"),
            ),
        )
        return int(cur.lastrowid)

    def append_event(
        self,
        kind: str,
        data: dict[str, Any] | None = None,
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        part_id: str | None = None,
        actor: str = "",
    ) -> int:
        """Append one event (its own transaction); returns its sequence number."""
        with self._tx() as c:
            return self._event(
                c, kind, data, plan_id=plan_id, run_id=run_id, part_id=part_id, actor=actor
            )

    def append_events(self, events: Iterable[dict[str, Any]]) -> list[int]:
        """Append several events in one transaction (all or none). Each item: the keyword
        arguments of `append_event` (`kind`, `data`, `plan_id`, `run_id`, `part_id`, `actor`)."""
        items = list(events)
        with self._tx() as c:
            out = []
            for i, e in enumerate(items):
                if not isinstance(e, dict) or "kind" not in e:
                    raise ValidationError("each event needs a 'kind'", path=f"[{i}]")
                extra = set(e) - {"kind", "data", "plan_id", "run_id", "part_id", "actor"}
                if extra:
                    raise ValidationError(f"unknown field(s) {sorted(extra)}", path=f"[{i}]")
                out.append(self._event(c, **e))
            return out

    def events(
        self,
        *,
        since_seq: int = 0,
        plan_id: str | None = None,
        run_id: int | None = None,
        part_id: str | None = None,
        kind: str | None = None,
        limit: int | None = None,
    ) -> list[Event]:
        """Events with `seq > since_seq`, oldest first; `kind` ending in `.` matches a prefix."""
        sql, args = (
            "SELECT seq, ts, kind, plan_id, run_id, part_id, actor, data FROM events WHERE seq > ?",
            [since_seq],
        )
        for col, val in (("plan_id", plan_id), ("run_id", run_id), ("part_id", part_id)):
            if val is not None:
                sql += f" AND {col} = ?"
                args.append(val)
        if kind is not None:
            if kind.endswith("."):
                sql += " AND substr(kind, 1, ?) = ?"
                args += [len(kind), kind]
            else:
                sql += " AND kind = ?"
                args.append(kind)
        sql += " ORDER BY seq"
        if limit is not None:
            sql += " LIMIT ?"
            args.append(int(limit))
        return [
            Event(r[0], r[1], r[2], r[3], r[4], r[5], r[6], json.loads(r[7]))
            for r in self._read(sql, args)
        ]

    def last_event_seq(self) -> int:
        """The sequence number of the newest event (0: none yet)."""
        return int(self._read("SELECT COALESCE(MAX(seq), 0) FROM events")[0][0])

    # ---- plans --------------------------------------------------------------------------------
    def plan_ids(self) -> list[str]:
        return [r[0] for r in self._read("SELECT id FROM plans ORDER BY position")]

    def _plan_id(self, plan_id: str | None) -> str:
        if plan_id is not None:
            if not self._read("SELECT 1 FROM plans WHERE id = ?", (plan_id,)):
                raise StoreError(
                    f"no plan '{plan_id}' in {self._path}; plans are {self.plan_ids()}"
                )
            return plan_id
        ids = self.plan_ids()
        if len(ids) == 1:
            return ids[0]
        if not ids:
            raise StoreError(f"{self._path} holds no plan; import one first (rapid store import)")
        raise StoreError(f"{self._path} holds several plans {ids}; name one (plan_id / --plan)")

    def import_plan(
        self, plan: Plan, *, plan_id: str | None = None, source: str = "", actor: str = ""
    ) -> str:
        """Store `plan` (under `plan_id`, default its own id) in one transaction; returns the id.

        Refuses an id already in the store (`StoreError`): a plan is never silently replaced, so
        a part's history cannot be overwritten by an import.
        """
        if not isinstance(plan, Plan):
            raise ValidationError(f"import_plan takes a Plan, got {type(plan).__name__}")
        if plan_id is not None and plan_id != plan.id:
            plan = plan_from_dict({**plan.model_dump(mode="json"), "id": plan_id})
        pid = plan.id
        now = time.time()
        with self._tx() as c:
            if c.execute("SELECT 1 FROM plans WHERE id = ?", (pid,)).fetchone():
                raise StoreError(
                    f"plan '{pid}' is already in {self._path}; import it under another id"
                )
            position = c.execute("SELECT COALESCE(MAX(position), -1) + 1 FROM plans").fetchone()[0]
            c.execute(
                "INSERT INTO plans(id, position, doc, source, imported_at) VALUES (?, ?, ?, ?, ?)",
                (pid, position, _dumps(plan.model_dump(mode="json", exclude={"steps"}), "plan"),
                 _text(source, "source", max_len=4000), now),
            )  # fmt: skip
            for i, step in enumerate(plan.steps):
                c.execute(
                    "INSERT INTO steps(plan_id, id, position, doc) VALUES (?, ?, ?, ?)",
                    (
                        pid,
                        step.id,
                        i,
                        _dumps(step.model_dump(mode="json", exclude={"parts"}), "step"),
                    ),
                )
                for k, part in enumerate(step.parts):
                    self._insert_part(c, pid, step.id, k, part, now)
            states: dict[str, int] = {}
            for _, part in plan.iter_parts():
                states[part.state.value] = states.get(part.state.value, 0) + 1
            self._event(
                c,
                "plan.imported",
                {
                    "source": source,
                    "steps": len(plan.steps),
                    "parts": plan.count(),
                    "states": states,
                },
                plan_id=pid,
                actor=actor,
            )
        return pid

    def import_plan_data(self, data: Any, *, source: str = "", actor: str = "") -> str:
        """Validate a decoded plan document and import it; on `PlanError` nothing is stored."""
        return self.import_plan(plan_from_dict(data, source), source=source, actor=actor)

    def _insert_part(
        self, c: sqlite3.Connection, pid: str, step_id: str, position: int, part: Part, now: float
    ) -> None:
        c.execute(
            f"INSERT INTO parts({_PART_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 0, ?)",
            (
                pid,
                part.id,
                step_id,
                position,
                part.label,
                part.kind.value,
                part.state.value,
                None if part.pose is None else _dumps(part.pose.model_dump(mode="json"), "pose"),
                part.source.value,
                part.confidence,
                _dumps(part.model_dump(mode="json", exclude=_PART_DOC_EXCLUDE), "part"),
                now,
            ),
        )

    def export_plan(self, plan_id: str | None = None) -> Plan:
        """The plan as stored now (current states, poses, registrations)."""
        pid = self._plan_id(plan_id)
        with self._lock:
            c = self._c()
            c.execute("BEGIN")  # one consistent snapshot
            try:
                doc = json.loads(
                    c.execute("SELECT doc FROM plans WHERE id=?", (pid,)).fetchone()[0]
                )
                steps = c.execute(
                    "SELECT id, doc FROM steps WHERE plan_id=? ORDER BY position", (pid,)
                ).fetchall()
                rows = c.execute(
                    f"SELECT {_PART_COLUMNS} FROM parts WHERE plan_id=? ORDER BY step_id, position",
                    (pid,),
                ).fetchall()
            finally:
                c.execute("COMMIT")
        by_step: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            by_step.setdefault(r[2], []).append(self._part_dict(r))
        doc["steps"] = [
            {**json.loads(sdoc), "id": sid, "parts": by_step.get(sid, [])} for sid, sdoc in steps
        ]
        return plan_from_dict(doc, source=f"store plan '{pid}'")

    @staticmethod
    def _part_dict(r: Sequence[Any]) -> dict[str, Any]:
        d = json.loads(r[10])
        d.update(
            id=r[1],
            label=r[4],
            kind=r[5],
            state=r[6],
            is_removed=r[6] == PartState.REMOVED.value,
            pose=None if r[7] is None else json.loads(r[7]),
            source=r[8],
            confidence=r[9],
        )
        return d

    def _stored(self, r: Sequence[Any]) -> StoredPart:
        return StoredPart(r[0], r[2], Part.model_validate(self._part_dict(r)), int(r[11]), r[12])

    # ---- parts --------------------------------------------------------------------------------
    def parts(
        self,
        plan_id: str | None = None,
        *,
        step: str | None = None,
        label: str | None = None,
        state: str | PartState | Iterable[str | PartState] | None = None,
        kind: str | None = None,
        registered: bool | None = None,
    ) -> list[StoredPart]:
        """Parts in plan order, filtered by step id, label (case-insensitive), state(s), kind,
        and whether they have a pose."""
        pid = self._plan_id(plan_id)
        sql = (
            f"SELECT {', '.join('p.' + c.strip() for c in _PART_COLUMNS.split(','))} FROM parts p "
            "JOIN steps s ON s.plan_id = p.plan_id AND s.id = p.step_id WHERE p.plan_id = ?"
        )
        args: list[Any] = [pid]
        if step is not None:
            sql += " AND p.step_id = ?"
            args.append(step)
        if label is not None:
            sql += " AND p.label = ? COLLATE NOCASE"
            args.append(label.strip())
        if kind is not None:
            sql += " AND p.kind = ?"
            args.append(str(kind))
        if registered is not None:
            sql += " AND p.pose IS NOT NULL" if registered else " AND p.pose IS NULL"
        if state is not None:
            states = [state] if isinstance(state, str) else list(state)
            values = [PartState(s).value for s in states]
            sql += f" AND p.state IN ({', '.join('?' * len(values))})"
            args += values
        sql += " ORDER BY s.position, p.position"
        return [self._stored(r) for r in self._read(sql, args)]

    def part(self, part_id: str, plan_id: str | None = None) -> StoredPart:
        pid = self._plan_id(plan_id)
        rows = self._read(
            f"SELECT {_PART_COLUMNS} FROM parts WHERE plan_id=? AND id=?", (pid, part_id)
        )
        if not rows:
            raise StoreError(f"no part '{part_id}' in plan '{pid}'")
        return self._stored(rows[0])

    def counts(self, plan_id: str | None = None) -> dict[str, dict[str, int]]:
        """{step_id: {state: n}} for every step (steps without parts map to {})."""
        pid = self._plan_id(plan_id)
        out: dict[str, dict[str, int]] = {
            r[0]: {}
            for r in self._read("SELECT id FROM steps WHERE plan_id=? ORDER BY position", (pid,))
        }
        for step_id, state, n in self._read(
            "SELECT step_id, state, COUNT(*) FROM parts WHERE plan_id=? GROUP BY step_id, state",
            (pid,),
        ):
            out[step_id][state] = n
        return out

    def _locked_part(self, c: sqlite3.Connection, pid: str, part_id: str) -> tuple:
        row = c.execute(
            f"SELECT {_PART_COLUMNS} FROM parts WHERE plan_id=? AND id=?", (pid, part_id)
        ).fetchone()
        if row is None:
            raise StoreError(f"no part '{part_id}' in plan '{pid}'")
        return row

    def _set_state(
        self, c: sqlite3.Connection, pid: str, part_id: str, state: PartState, attempts_inc: int = 0
    ) -> None:
        c.execute(
            "UPDATE parts SET state=?, attempts=attempts+?, updated_at=? WHERE plan_id=? AND id=?",
            (state.value, attempts_inc, time.time(), pid, part_id),
        )

    def _check_run(self, c: sqlite3.Connection, pid: str, run_id: int | None) -> None:
        if run_id is None:
            return
        row = c.execute("SELECT plan_id, status FROM runs WHERE id=?", (run_id,)).fetchone()
        if row is None:
            raise StoreError(f"no run {run_id}")
        if row[0] != pid:
            raise StoreError(f"run {run_id} belongs to plan '{row[0]}', not '{pid}'")

    def begin_attempt(
        self,
        part_id: str,
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
        data: dict[str, Any] | None = None,
    ) -> StoredPart:
        """pending | failed | needs_human -> attempting (a retry counts as another attempt)."""
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            row = self._locked_part(c, pid, part_id)
            current = PartState(row[6])
            if current == PartState.REMOVED:
                raise StateTransitionError(
                    f"part '{part_id}' is already removed (confirmed); it is never attempted again"
                )
            check_transition(part_id, current, PartState.ATTEMPTING)
            self._set_state(c, pid, part_id, PartState.ATTEMPTING, attempts_inc=1)
            self._event(
                c,
                "part.attempt_started",
                {"from": current.value, "attempt": int(row[11]) + 1, **(data or {})},
                plan_id=pid,
                run_id=run_id,
                part_id=part_id,
                actor=actor,
            )
        return self.part(part_id, pid)

    def mark_removed(
        self,
        part_id: str,
        evidence: Evidence | dict[str, Any] | None,
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
    ) -> StoredPart:
        """attempting -> removed, only with `Evidence` of what sensed the removal.

        Raises `EvidenceRequiredError` when the evidence is missing or does not confirm the
        removal, or when the part is not being attempted. An operator uses `override` instead.
        """
        ev = self._evidence(part_id, evidence)
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            row = self._locked_part(c, pid, part_id)
            current = PartState(row[6])
            if current == PartState.REMOVED:
                raise StateTransitionError(f"part '{part_id}' is already removed")
            check_transition(part_id, current, PartState.REMOVED)
            self._set_state(c, pid, part_id, PartState.REMOVED)
            self._event(
                c,
                "part.removed",
                {"from": current.value, "evidence": ev.model_dump(mode="json")},
                plan_id=pid,
                run_id=run_id,
                part_id=part_id,
                actor=actor,
            )
        return self.part(part_id, pid)

    @staticmethod
    def _evidence(part_id: str, evidence: Any) -> Evidence:
        if evidence is None or (isinstance(evidence, dict) and not evidence):
            raise EvidenceRequiredError(
                f"marking part '{part_id}' removed needs evidence (sensor, current profile and/or "
                "post-check); an operator can use override(part, 'removed', operator=, reason=)"
            )
        if isinstance(evidence, Evidence):
            return evidence
        if not isinstance(evidence, dict):
            raise EvidenceRequiredError(
                f"evidence for part '{part_id}' must be an Evidence record, got "
                f"{type(evidence).__name__}"
            )
        try:
            return Evidence.model_validate(evidence)
        except pydantic.ValidationError as exc:
            problems = "; ".join(
                f"{format_path(e['loc'])}: {e['msg'].removeprefix('Value error, ')}"
                for e in exc.errors()
            )
            raise EvidenceRequiredError(
                f"evidence for part '{part_id}' is not valid: {problems}"
            ) from None

    def record_outcome(
        self,
        part_id: str,
        state: str | PartState,
        *,
        reason: str,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
        data: dict[str, Any] | None = None,
    ) -> StoredPart:
        """Set a non-removal outcome: failed, needs_human, skipped, or back to pending."""
        target = PartState(state)
        if target == PartState.REMOVED:
            raise EvidenceRequiredError(
                f"record_outcome cannot mark part '{part_id}' removed: use mark_removed with "
                "evidence, or an operator override"
            )
        if target not in OUTCOMES:
            raise StateTransitionError(
                f"record_outcome sets one of {sorted(s.value for s in OUTCOMES)}, not "
                f"'{target.value}' (begin_attempt starts an attempt)"
            )
        why = _text(reason, "reason", required=True)
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            current = PartState(self._locked_part(c, pid, part_id)[6])
            check_transition(part_id, current, target)
            self._set_state(c, pid, part_id, target)
            self._event(
                c,
                "part.outcome",
                {"from": current.value, "to": target.value, "reason": why, **(data or {})},
                plan_id=pid,
                run_id=run_id,
                part_id=part_id,
                actor=actor,
            )
        return self.part(part_id, pid)

    def override(
        self,
        part_id: str,
        state: str | PartState,
        *,
        operator: str,
        reason: str,
        plan_id: str | None = None,
        run_id: int | None = None,
    ) -> StoredPart:
        """An operator sets a part's state directly (any state, `removed` included).

        A distinct, logged action: the event `part.override` records the operator's name, the
        reason, and the states before and after. Authenticating the operator is the caller's duty
        (the console asks for a token); the store refuses a blank name or reason.
        """
        target = PartState(state)
        who = _text(operator, "operator", required=True, max_len=200)
        why = _text(reason, "reason", required=True)
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            current = PartState(self._locked_part(c, pid, part_id)[6])
            self._set_state(c, pid, part_id, target)
            self._event(
                c,
                "part.override",
                {"from": current.value, "to": target.value, "operator": who, "reason": why},
                plan_id=pid,
                run_id=run_id,
                part_id=part_id,
                actor=who,
            )
        return self.part(part_id, pid)

    def register_part(
        self,
        part_id: str,
        pose: Pose | dict[str, Any],
        *,
        source: str | PartSource = PartSource.VISION,
        confidence: float = 1.0,
        detection_id: int | None = None,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
    ) -> StoredPart:
        """Set a part's pose (battery frame) from a scan or teaching; its state is unchanged."""
        try:
            pose = pose if isinstance(pose, Pose) else Pose.model_validate(pose)
        except pydantic.ValidationError as exc:
            e = exc.errors()[0]
            raise ValidationError(
                e["msg"].removeprefix("Value error, "), path="pose." + format_path(e["loc"])
            ) from None
        src = PartSource(source)
        if (
            isinstance(confidence, bool)
            or not isinstance(confidence, int | float)
            or not math.isfinite(confidence)
            or not 0.0 <= confidence <= 1.0
        ):
            raise ValidationError(
                f"confidence must be in [0, 1], got {confidence!r}", path="confidence"
            )
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            row = self._locked_part(c, pid, part_id)
            if (
                detection_id is not None
                and not c.execute("SELECT 1 FROM detections WHERE id=?", (detection_id,)).fetchone()
            ):
                raise StoreError(f"no detection {detection_id}")
            pose_json = _dumps(pose.model_dump(mode="json"), "pose")
            c.execute(
                "UPDATE parts SET pose=?, source=?, confidence=?, updated_at=? WHERE plan_id=? AND id=?",
                (pose_json, src.value, float(confidence), time.time(), pid, part_id),
            )
            if detection_id is not None:
                c.execute(
                    "UPDATE detections SET part_id=?, plan_id=? WHERE id=?",
                    (part_id, pid, detection_id),
                )
            self._event(
                c,
                "part.registered",
                {
                    "pose": json.loads(pose_json),
                    "previous_pose": None if row[7] is None else json.loads(row[7]),
                    "source": src.value,
                    "confidence": float(confidence),
                    "detection_id": detection_id,
                },
                plan_id=pid,
                run_id=run_id,
                part_id=part_id,
                actor=actor,
            )
        return self.part(part_id, pid)

    def add_part(
        self,
        step_id: str,
        part: Part | dict[str, Any],
        *,
        reason: str,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
    ) -> StoredPart:
        """Add a part the plan missed (a false negative, a part a scan found) to a step, pending."""
        if not isinstance(part, Part):
            try:
                part = Part.model_validate(part)
            except pydantic.ValidationError as exc:
                e = exc.errors()[0]
                raise PlanError(
                    e["msg"].removeprefix("Value error, "), path=format_path(e["loc"])
                ) from None
        if part.state != PartState.PENDING:
            raise StateTransitionError(f"a new part starts pending, not '{part.state.value}'")
        why = _text(reason, "reason", required=True)
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            self._check_run(c, pid, run_id)
            if not c.execute(
                "SELECT 1 FROM steps WHERE plan_id=? AND id=?", (pid, step_id)
            ).fetchone():
                raise StoreError(f"no step '{step_id}' in plan '{pid}'")
            if c.execute("SELECT 1 FROM parts WHERE plan_id=? AND id=?", (pid, part.id)).fetchone():
                raise StoreError(f"part '{part.id}' already exists in plan '{pid}'")
            n = c.execute(
                "SELECT COALESCE(MAX(position), -1) + 1 FROM parts WHERE plan_id=? AND step_id=?",
                (pid, step_id),
            ).fetchone()[0]
            self._insert_part(c, pid, step_id, n, part, time.time())
            self._event(
                c,
                "part.added",
                {"step_id": step_id, "reason": why, "part": part.model_dump(mode="json")},
                plan_id=pid,
                run_id=run_id,
                part_id=part.id,
                actor=actor,
            )
        return self.part(part.id, pid)

    def recover_interrupted(self, plan_id: str | None = None, *, actor: str = "") -> list[str]:
        """After a crash: parts left `attempting` go back to `pending` and runs left `running`
        become `interrupted`, each with an event. Returns the part ids reset. Removed parts
        stay removed."""
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            ids = [
                r[0]
                for r in c.execute(
                    "SELECT id FROM parts WHERE plan_id=? AND state='attempting' ORDER BY id",
                    (pid,),
                )
            ]
            for part_id in ids:
                self._set_state(c, pid, part_id, PartState.PENDING)
                self._event(
                    c,
                    "part.attempt_interrupted",
                    {"from": "attempting", "to": "pending"},
                    plan_id=pid,
                    part_id=part_id,
                    actor=actor,
                )
            runs = [
                r[0]
                for r in c.execute(
                    "SELECT id FROM runs WHERE plan_id=? AND status IN ('running', 'paused')",
                    (pid,),
                )
            ]
            for run_id in runs:
                c.execute(
                    "UPDATE runs SET status='interrupted', ended_at=? WHERE id=?",
                    (time.time(), run_id),
                )
                self._event(c, "run.interrupted", {}, plan_id=pid, run_id=run_id, actor=actor)
        return ids

    # ---- runs ---------------------------------------------------------------------------------
    def start_run(
        self, plan_id: str | None = None, *, meta: dict[str, Any] | None = None, actor: str = ""
    ) -> int:
        """A new run of the plan (status `running`); returns its id."""
        pid = self._plan_id(plan_id)
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO runs(plan_id, status, started_at, meta) VALUES (?, 'running', ?, ?)",
                (pid, time.time(), _dumps(meta or {}, "run meta")),
            )
            run_id = int(cur.lastrowid)
            self._event(
                c, "run.started", {"meta": meta or {}}, plan_id=pid, run_id=run_id, actor=actor
            )
        return run_id

    def set_run_status(
        self,
        run_id: int,
        status: str | RunStatus,
        *,
        actor: str = "",
        data: dict[str, Any] | None = None,
    ) -> Run:
        """Pause, resume (`running`) or end a run (completed, stopped, failed)."""
        target = RunStatus(status)
        with self._tx() as c:
            row = c.execute("SELECT plan_id, status FROM runs WHERE id=?", (run_id,)).fetchone()
            if row is None:
                raise StoreError(f"no run {run_id}")
            current = RunStatus(row[1])
            if current not in (RunStatus.RUNNING, RunStatus.PAUSED):
                raise StateTransitionError(f"run {run_id} has ended ({current.value})")
            ended = None if target in (RunStatus.RUNNING, RunStatus.PAUSED) else time.time()
            c.execute(
                "UPDATE runs SET status=?, ended_at=? WHERE id=?", (target.value, ended, run_id)
            )
            self._event(
                c,
                f"run.{target.value}",
                {"from": current.value, **(data or {})},
                plan_id=row[0],
                run_id=run_id,
                actor=actor,
            )
        return self.run(run_id)

    def end_run(self, run_id: int, status: str | RunStatus = RunStatus.COMPLETED, **kw: Any) -> Run:
        if RunStatus(status) in (RunStatus.RUNNING, RunStatus.PAUSED):
            raise StateTransitionError("end_run takes completed, stopped or failed")
        return self.set_run_status(run_id, status, **kw)

    def run(self, run_id: int) -> Run:
        rows = self._read(
            "SELECT id, plan_id, status, started_at, ended_at, meta FROM runs WHERE id=?", (run_id,)
        )
        if not rows:
            raise StoreError(f"no run {run_id}")
        r = rows[0]
        return Run(r[0], r[1], RunStatus(r[2]), r[3], r[4], json.loads(r[5]))

    def runs(self, plan_id: str | None = None, status: str | None = None) -> list[Run]:
        sql, args = "SELECT id, plan_id, status, started_at, ended_at, meta FROM runs WHERE 1=1", []
        if plan_id is not None:
            sql += " AND plan_id=?"
            args.append(plan_id)
        if status is not None:
            sql += " AND status=?"
            args.append(RunStatus(status).value)
        return [
            Run(r[0], r[1], RunStatus(r[2]), r[3], r[4], json.loads(r[5]))
            for r in self._read(sql + " ORDER BY id", args)
        ]

    # ---- detections ---------------------------------------------------------------------------
    def add_detections(
        self,
        records: Iterable[DetectionRecord | dict[str, Any]],
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        actor: str = "",
    ) -> list[int]:
        """Store a batch of detections (one transaction); returns their ids in order."""
        recs: list[DetectionRecord] = []
        for i, r in enumerate(records):
            try:
                recs.append(
                    r if isinstance(r, DetectionRecord) else DetectionRecord.model_validate(r)
                )
            except pydantic.ValidationError as exc:
                e = exc.errors()[0]
                raise ValidationError(
                    e["msg"].removeprefix("Value error, "), path=f"[{i}]." + format_path(e["loc"])
                ) from None
        pid = self._plan_id(plan_id) if (plan_id is not None or self.plan_ids()) else None
        now = time.time()
        with self._tx() as c:
            if pid is not None:
                self._check_run(c, pid, run_id)
            ids = []
            for r in recs:
                if r.part_id is not None and (
                    pid is None
                    or not c.execute(
                        "SELECT 1 FROM parts WHERE plan_id=? AND id=?", (pid, r.part_id)
                    ).fetchone()
                ):
                    raise StoreError(f"detection matched to unknown part '{r.part_id}'")
                cur = c.execute(
                    "INSERT INTO detections(plan_id, run_id, part_id, label, score, frame, x, y, z, "
                    "box_2d, extent, image_ref, rejected, reject_reason, created_at, meta) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        pid,
                        run_id,
                        r.part_id,
                        r.label,
                        r.score,
                        r.frame,
                        r.centroid.x,
                        r.centroid.y,
                        r.centroid.z,
                        None if r.box_2d is None else _dumps(list(r.box_2d), "box_2d"),
                        None if r.extent_m is None else _dumps(r.extent_m.model_dump(), "extent"),
                        r.image_ref,
                        int(r.rejected),
                        r.reject_reason,
                        now,
                        _dumps(r.meta, "meta"),
                    ),
                )
                ids.append(int(cur.lastrowid))
            self._event(
                c,
                "detections.added",
                {"ids": ids, "labels": sorted({r.label for r in recs})},
                plan_id=pid,
                run_id=run_id,
                actor=actor,
            )
        return ids

    def detections(
        self,
        *,
        plan_id: str | None = None,
        run_id: int | None = None,
        label: str | None = None,
        part_id: str | None = None,
        include_rejected: bool = False,
    ) -> list[StoredDetection]:
        sql = (
            "SELECT id, plan_id, run_id, part_id, label, score, frame, x, y, z, box_2d, extent, "
            "image_ref, rejected, reject_reason, created_at, meta FROM detections WHERE 1=1"
        )
        args: list[Any] = []
        for col, val in (("plan_id", plan_id), ("run_id", run_id), ("part_id", part_id)):
            if val is not None:
                sql += f" AND {col}=?"
                args.append(val)
        if label is not None:
            sql += " AND label = ? COLLATE NOCASE"
            args.append(label.strip())
        if not include_rejected:
            sql += " AND rejected = 0"
        out = []
        for r in self._read(sql + " ORDER BY id", args):
            rec = DetectionRecord(
                label=r[4],
                score=r[5],
                frame=r[6],
                centroid={"x": r[7], "y": r[8], "z": r[9]},
                box_2d=None if r[10] is None else tuple(json.loads(r[10])),
                extent_m=None if r[11] is None else json.loads(r[11]),
                image_ref=r[12],
                part_id=r[3],
                rejected=bool(r[13]),
                reject_reason=r[14],
                meta=json.loads(r[16]),
            )
            out.append(StoredDetection(r[0], r[1], r[2], r[15], rec))
        return out

    def reject_detection(self, detection_id: int, reason: str, *, actor: str = "") -> None:
        """Flag a detection as a false positive (kept, never deleted), with an event."""
        why = _text(reason, "reason", required=True)
        with self._tx() as c:
            row = c.execute(
                "SELECT plan_id, run_id FROM detections WHERE id=?", (detection_id,)
            ).fetchone()
            if row is None:
                raise StoreError(f"no detection {detection_id}")
            c.execute(
                "UPDATE detections SET rejected=1, reject_reason=? WHERE id=?", (why, detection_id)
            )
            self._event(
                c,
                "detection.rejected",
                {"detection_id": detection_id, "reason": why},
                plan_id=row[0],
                run_id=row[1],
                actor=actor,
            )

    # ---- health -------------------------------------------------------------------------------
    def integrity_check(self) -> str:
        """`PRAGMA integrity_check` ('ok' when sound) plus a foreign-key check."""
        result = "; ".join(str(r[0]) for r in self._read("PRAGMA integrity_check"))
        fk = self._read("PRAGMA foreign_key_check")
        return result if not fk else f"{result}; foreign key violations: {len(fk)}"

    def summary(self) -> dict[str, Any]:
        """Counts for `rapid store status`."""
        with self._lock:
            c = self._c()
            n = {t: c.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("plans", "parts", "runs", "detections", "events")}  # noqa: E501  # fmt: skip
            mode = c.execute("PRAGMA journal_mode").fetchone()[0]
        return {
            "path": str(self._path),
            "journal_mode": mode,
            "schema_version": SCHEMA_VERSION,
            **n,
        }
