"""200 concurrent clients on the console (its own process, as `rapid console` serves it) while a
job writes the store as a demo does: every client answered, p99 <= 1 s. (The full figure, with a
real demo: `rapid bench console`, docs/BENCHMARKS.md.)"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import pytest

from rapid.cell.spec import CellSpec
from rapid.hmi.load import MAIN_VIEWS, hammer
from rapid.plan.templates import ioniq5
from rapid.store.evidence import Evidence
from rapid.store.store import Store

EVIDENCE = Evidence.model_validate(
    {"sensor": "nutrunner_current", "skill": "test",
     "current_profile": {"samples": 50, "duration_s": 1.0, "peak_a": 9.0, "mean_a": 3.0,
                         "final_a": 0.8, "breakaway": True, "free_spin": True}}
)  # fmt: skip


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

    def job():  # a run removing the cover's fasteners one after another, as the executor does
        with Store.open(path) as store:
            parts = [p.id for p in store.parts(step="s02")]
            for pid in parts:
                if stop.is_set():
                    return
                store.begin_attempt(pid, run_id=run, actor="skill")
                store.mark_removed(pid, EVIDENCE, run_id=run, actor="skill")
                store.update_run(run, sim_time_s=written["n"] * 5.0)
                written["n"] += 1
                stop.wait(0.02)

    writer = threading.Thread(target=job, daemon=True)
    try:
        assert "RAPID console" in proc.stderr.readline()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=10) as r:
            assert r.status == 200
        writer.start()
        result = hammer(port, clients=200)
        busy = writer.is_alive()
    finally:
        stop.set()
        writer.join(timeout=10)
        proc.terminate()
        proc.wait(timeout=20)
    summary = result.as_dict()
    assert busy and written["n"] > 0, "the store was not being written while measured"
    assert result.answered == 200 * len(MAIN_VIEWS), summary
    assert not result.failures, summary
    assert result.percentile(99) <= 1.0, summary
