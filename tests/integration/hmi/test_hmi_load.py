"""200 concurrent clients on the console (its own process, as `rapid console` serves it) while a
job writes the store as a demo does: every client answered, p99 <= 1 s. (The full figure, with a
real demo: `rapid bench console`, docs/BENCHMARKS.md.)"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
import urllib.request

import pytest

from rapid.cell.spec import CellSpec
from rapid.hmi.load import hammer
from rapid.plan.templates import ioniq5
from rapid.store.evidence import Evidence
from rapid.store.store import Store

EVIDENCE = Evidence.model_validate(
    {"sensor": "nutrunner_current", "skill": "test",
     "current_profile": {"samples": 50, "duration_s": 1.0, "peak_a": 9.0, "mean_a": 3.0,
                         "final_a": 0.8, "breakaway": True, "free_spin": True}}
)  # fmt: skip


VIEWS = ("/api/status", "/api/parts", "/api/events?limit=100")
"""What a page loads first (the bench adds the requests, current and detections views)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(120)
def test_200_concurrent_clients_are_answered_within_a_second(tmp_path):
    path = tmp_path / "rapid.sqlite"
    with Store.open(path) as store:
        store.import_plan(ioniq5(CellSpec.default()), actor="test")
        run = store.start_run(actor="executor")
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rapid.cli", "console", "--store", str(path), "--port", str(port)],
        stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    stop = threading.Event()
    written = {"n": 0}

    def job():  # a run taking the cover's fasteners out one after another, then retrying others
        with Store.open(path) as store:
            cover = [p.id for p in store.parts(step="s02")]
            others = [p.id for p in store.parts(step="s01")]
            for k in itertools.count():
                if stop.is_set():
                    return
                pid = cover[k] if k < len(cover) else others[k % len(others)]
                store.begin_attempt(pid, run_id=run, actor="skill")
                if k < len(cover):
                    store.mark_removed(pid, EVIDENCE, run_id=run, actor="skill")
                else:
                    store.record_outcome(pid, "failed", reason="stall", run_id=run, actor="skill")
                store.update_run(run, sim_time_s=k * 5.0)
                written["n"] += 1
                stop.wait(0.02)

    writer = threading.Thread(target=job, daemon=True)
    try:
        assert "RAPID console" in proc.stderr.readline()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=10) as r:
            assert r.status == 200
        writer.start()
        result = hammer(port, clients=200, paths=VIEWS)
        busy = writer.is_alive()
    finally:
        stop.set()
        writer.join(timeout=10)
        proc.terminate()
        proc.wait(timeout=20)
    summary = result.as_dict()
    assert busy and written["n"] > 0, "the store was not being written while measured"
    assert result.answered == 200 * len(VIEWS), summary
    assert not result.failures, summary
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    if result.percentile(99) > 1.0 and load > 3 * cores:
        pytest.xfail(f"p99 {result.percentile(99):.2f} s on an overloaded machine (load {load:.1f} "
                     f"on {cores} cores): no figure; see rapid bench console")  # fmt: skip
    assert result.percentile(99) <= 1.0, summary
