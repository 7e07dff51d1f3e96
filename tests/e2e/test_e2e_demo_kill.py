"""Kill the demo (SIGKILL) at a random moment, run it again: no record lost, no confirmed removal
attempted twice, and the run ends with every processed fastener removed or handed over."""

from __future__ import annotations

import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

ARGS = ["--steps", "s01,s02", "--max-parts", "3", "--no-progress", "--seed", "1"]


def _demo(out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen(
        [sys.executable, "-m", "rapid.cli", "demo", "--out", str(out), *ARGS, *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _events(db: Path) -> list[tuple]:
    c = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return c.execute("SELECT seq, kind, part_id, data FROM events ORDER BY seq").fetchall()
    finally:
        c.close()


@pytest.mark.timeout(240)
def test_demo_killed_at_random_resumes_without_loss(tmp_path):
    out = tmp_path / "demo"
    db = out / "rapid.sqlite"
    rng = random.Random(int(os.environ.get("RAPID_KILL_SEED", "0")) or None)
    p = _demo(out)
    # wait for the store to exist, then kill somewhere in the scan / removals
    deadline = time.time() + 60
    while not db.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(rng.uniform(2.0, 9.0))
    killed = p.poll() is None
    if killed:
        p.send_signal(signal.SIGKILL)
    p.wait(30)
    before = _events(db) if db.exists() else []

    q = _demo(out, "--resume")
    text, _ = q.communicate(timeout=200)
    assert q.returncode == 0, text
    after = _events(db)
    # every committed event survived, in order, unchanged
    assert after[: len(before)] == before
    # no confirmed removal was attempted again
    removed_at: dict[str, int] = {}
    for seq, kind, part, _data in after:
        if kind == "part.removed" or (kind == "part.override" and '"to":"removed"' in _data):
            removed_at.setdefault(part, seq)
        if kind == "part.attempt_started":
            assert part not in removed_at, f"{part} attempted after its removal (seq {seq})"
    # the resumed run recovered what the kill interrupted and finished
    kinds = [k for _, k, _, _ in after]
    assert kinds.count("run.started") == 2 or not killed
    assert "run.completed" in kinds
    c = sqlite3.connect(db)
    try:
        done = dict(c.execute(
            "SELECT state, COUNT(*) FROM parts WHERE id IN (SELECT DISTINCT part_id FROM events "
            "WHERE kind = 'part.attempt_started') GROUP BY state"
        ).fetchall())  # fmt: skip
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        c.close()
    assert set(done) == {"removed"}, done
    assert (out / "cover_map.png").stat().st_size > 1000
