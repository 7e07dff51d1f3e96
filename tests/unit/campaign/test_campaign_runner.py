"""The campaign runner: the same rows serial, in processes and on Ray; streaming and resuming."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rapid.campaign import Trial, read_records, run_campaign
from rapid.campaign.probe import ProbeConfig, environment_trial, probe_trial
from rapid.errors import ValidationError

SRC = str(Path(__file__).resolve().parents[3] / "src")


def _trials(n: int, iterations: int = 5, **kw) -> list[Trial]:
    return [Trial(f"probe/{k}", probe_trial, ProbeConfig(k, iterations, **kw)) for k in range(n)]


def _result_bytes(res) -> bytes:
    return "\n".join(r.result_line() for r in res.records).encode()


def test_processes_give_byte_identical_rows_in_trial_order(tmp_path):
    trials = _trials(6)
    serial = run_campaign(trials, workers=1, progress=False)
    procs = run_campaign(trials, workers=2, progress=False, results_path=tmp_path / "p.jsonl")
    assert serial.backend == "serial" and procs.backend == "processes"
    assert [r.key for r in procs.records] == [t.key for t in trials]
    assert _result_bytes(procs) == _result_bytes(serial)
    # the file holds every trial once, with the same result as the serial run
    held = read_records(tmp_path / "p.jsonl")
    assert sorted(held) == sorted(t.key for t in trials)
    assert all(held[r.key].result == r.result for r in serial.records)


def test_workers_run_each_trial_on_one_thread_the_detector_included():
    names = ("OMP_NUM_THREADS", "LP_NUM_THREADS", "RAPID_INFERENCE_THREADS")
    trials = [Trial(f"env/{k}", environment_trial, names) for k in range(2)]
    res = run_campaign(trials, workers=2, progress=False)
    assert res.backend == "processes"
    assert all(r.result == dict.fromkeys(names, "1") for r in res.records)


def test_ray_local_gives_the_same_rows():
    pytest.importorskip("ray")
    trials = _trials(4)
    serial = run_campaign(trials, workers=1, progress=False)
    on_ray = run_campaign(trials, workers=2, ray="", progress=False)
    assert on_ray.backend == "ray"
    assert _result_bytes(on_ray) == _result_bytes(serial)


def test_a_failing_trial_is_recorded_and_the_campaign_goes_on(tmp_path):
    trials = _trials(3)
    trials[1] = Trial("probe/1", probe_trial, ProbeConfig(1, fail=True))
    res = run_campaign(trials, workers=2, progress=False, results_path=tmp_path / "r.jsonl")
    assert [r.ok for r in res.records] == [True, False, True]
    assert "probe 1 asked to fail" in res.failures[0].error
    # a failure counts as finished: a rerun does not redo it
    again = run_campaign(trials, workers=1, progress=False, results_path=tmp_path / "r.jsonl")
    assert again.executed == []
    assert [r.ok for r in again.records] == [True, False, True]


@pytest.mark.parametrize(
    ("trials", "field"),
    [
        ([Trial("a", probe_trial, ProbeConfig(0)), Trial("a", probe_trial, ProbeConfig(1))], "key"),
        ([Trial("a", lambda c: {}, None)], "fn"),
    ],
)
def test_bad_campaigns_are_refused(trials, field):
    with pytest.raises(ValidationError) as exc:
        run_campaign(trials, progress=False)
    assert exc.value.path == field


def test_workers_below_one_is_refused():
    with pytest.raises(ValidationError, match="workers"):
        run_campaign(_trials(1), workers=0, progress=False)


def test_a_results_file_of_another_config_is_refused_and_kept(tmp_path):
    path = tmp_path / "r.jsonl"
    run_campaign(_trials(2, iterations=1), progress=False, results_path=path)
    before = path.read_bytes()
    with pytest.raises(ValidationError, match="another config"):
        run_campaign(_trials(2, iterations=2), progress=False, results_path=path)
    assert path.read_bytes() == before
    fresh = run_campaign(_trials(2, iterations=2), progress=False, results_path=path, fresh=True)
    assert len(fresh.executed) == 2


def test_a_torn_last_line_is_redone(tmp_path):
    path = tmp_path / "r.jsonl"
    full = run_campaign(_trials(3), progress=False, results_path=path)
    lines = path.read_bytes().split(b"\n")
    path.write_bytes(b"\n".join(lines[:2]) + b"\n" + lines[2][:20])  # killed mid-write
    res = run_campaign(_trials(3), progress=False, results_path=path)
    assert res.executed == ["probe/2"]
    assert _result_bytes(res) == _result_bytes(full)
    assert len(read_records(path)) == 3


def test_a_malformed_line_in_the_middle_is_an_error_naming_it(tmp_path):
    path = tmp_path / "r.jsonl"
    run_campaign(_trials(2), progress=False, results_path=path)
    lines = path.read_text().splitlines()
    path.write_text(lines[0] + "\n{not json\n" + lines[1] + "\n")
    with pytest.raises(ValidationError, match=r"r\.jsonl:2"):
        run_campaign(_trials(2), progress=False, results_path=path)


def test_a_campaign_killed_with_sigkill_resumes_without_redoing_finished_trials(tmp_path):
    path, journal = tmp_path / "r.jsonl", tmp_path / "journal"
    journal.mkdir()
    n, iterations = 12, 4000  # long enough that the kill lands mid-campaign
    script = textwrap.dedent(
        f"""
        from rapid.campaign import Trial, run_campaign
        from rapid.campaign.probe import ProbeConfig, environment_trial, probe_trial
        trials = [Trial(f"probe/{{k}}", probe_trial, ProbeConfig(k, {iterations},
                  journal_dir={str(journal)!r})) for k in range({n})]
        run_campaign(trials, workers=2, progress=False, results_path={str(path)!r})
        """
    )
    env = dict(os.environ, PYTHONPATH=SRC)
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if path.exists() and path.read_bytes().count(b"\n") >= 3:
                break
            assert proc.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the runner and its workers, at once
    finally:
        proc.wait(timeout=30)
    finished = set(read_records(path))
    assert 3 <= len(finished) < n
    runs_before = {k: len(list(journal.glob(f"{k}.*"))) for k in range(n)}

    res = run_campaign(
        _trials(n, iterations, journal_dir=str(journal)),
        workers=2,
        progress=False,
        results_path=path,
    )
    assert set(res.executed) == {f"probe/{k}" for k in range(n)} - finished
    for k in range(n):
        runs = len(list(journal.glob(f"{k}.*")))
        if f"probe/{k}" in finished:
            assert runs == runs_before[k] == 1, f"finished trial probe/{k} ran again"
        else:
            assert runs == runs_before[k] + 1
    serial = run_campaign(_trials(n, iterations), workers=1, progress=False)
    assert _result_bytes(res) == _result_bytes(serial)
    assert len(path.read_text().splitlines()) == n
    assert all(json.loads(line)["ok"] for line in path.read_text().splitlines())


def test_a_results_folder_names_the_file_after_the_trials(tmp_path):
    first = run_campaign(_trials(2, 1), progress=False, results_dir=tmp_path, label="probe")
    again = run_campaign(_trials(2, 1), progress=False, results_dir=tmp_path, label="probe")
    other = run_campaign(_trials(2, 2), progress=False, results_dir=tmp_path, label="probe")
    assert first.results_path == again.results_path != other.results_path
    assert first.results_path.parent == tmp_path and first.results_path.name.startswith("probe-")
    assert again.executed == [] and len(other.executed) == 2
