"""A writer killed by SIGKILL mid-write loses no committed event and leaves no partial one, while
readers in other connections keep reading consistent snapshots (WAL)."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from rapid.plan.templates import ioniq5
from rapid.store import Store

BATCH = 5

WRITER = r"""
import hashlib, sys
from rapid.store import Store
path, child = sys.argv[1], int(sys.argv[2])
store = Store.open(path)
store.recover_interrupted()  # as a restarted job does: the killed writer's attempt in progress
parts = [p.id for p in store.parts(step="s02")]
i = 0
while True:
    payload = f"{child}-{i}-" + "x" * (i % 97)
    digest = hashlib.sha256(payload.encode()).hexdigest()
    batch = f"{child}:{i}"
    seqs = store.append_events(
        [{"kind": "test.write", "data": {"batch": batch, "k": k, "payload": payload, "sha": digest}}
         for k in range(5)]
    )
    part = parts[i % len(parts)]
    store.begin_attempt(part, data={"batch": batch})
    store.record_outcome(part, "failed", reason="test", data={"batch": batch})
    print(batch, seqs[-1], flush=True)
    i += 1
"""


def _check_snapshot(store: Store) -> Counter:
    """Every batch in the store is complete and intact; returns events per batch."""
    events = store.events(kind="test.write")
    per_batch = Counter(e.data["batch"] for e in events)
    assert set(per_batch.values()) <= {BATCH}, f"partial batch: {per_batch}"
    for e in events:
        assert hashlib.sha256(e.data["payload"].encode()).hexdigest() == e.data["sha"]
    return per_batch


def _kill_after(proc: subprocess.Popen, lines: int, seen: list[tuple[str, int]]) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + 60
    while len(seen) < lines:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"writer died early: {proc.stderr.read() if proc.stderr else ''}")
        batch, seq = line.split()
        seen.append((batch, int(seq)))
        assert time.monotonic() < deadline, "writer too slow"
    os.kill(proc.pid, signal.SIGKILL)  # mid-loop: almost surely inside a transaction
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read() if proc.stderr else ""


@pytest.mark.timeout(120)
def test_sigkill_writer_loses_nothing_committed(tmp_path: Path) -> None:
    db = tmp_path / "rapid.sqlite"
    with Store.open(db) as s:
        s.import_plan(ioniq5())
    committed: list[tuple[str, int]] = []
    reader_errors: list[BaseException] = []
    reads = {"n": 0}
    stop = threading.Event()

    def reader() -> None:
        try:
            with Store.open(db, readonly=True) as r:
                while not stop.is_set():
                    _check_snapshot(r)
                    assert r.integrity_check() == "ok" if reads["n"] % 50 == 0 else True
                    reads["n"] += 1
        except BaseException as exc:  # reported below
            reader_errors.append(exc)

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for child in range(3):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(db), str(child)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        _kill_after(proc, lines=(child + 1) * 40, seen=committed)
    stop.set()
    thread.join(timeout=30)
    assert not reader_errors, reader_errors
    assert reads["n"] > 0

    with Store.open(db) as store:
        assert store.integrity_check() == "ok"
        per_batch = _check_snapshot(store)
        for batch, _seq in committed:
            assert per_batch[batch] == BATCH, f"committed batch {batch} lost"
        # sequence numbers have no holes: a killed transaction left nothing, not even a number
        seqs = [e.seq for e in store.events()]
        assert seqs == list(range(1, len(seqs) + 1))
        assert max(seq for _, seq in committed) <= seqs[-1]
        # each committed batch also has its part transitions, in order
        for batch, _ in committed[-5:]:
            kinds = [e.kind for e in store.events() if e.data.get("batch") == batch]
            assert kinds == ["test.write"] * BATCH + ["part.attempt_started", "part.outcome"]
        # a part may have been left mid-attempt by the kill; recovery resets it
        store.recover_interrupted()
        assert not store.parts(state="attempting")
        assert store.export_plan().count() == 235
