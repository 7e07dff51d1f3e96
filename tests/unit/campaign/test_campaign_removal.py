"""`rapid bench removal` through the campaign runner: the same rows serial, in processes, on Ray."""

from __future__ import annotations

import json

import pytest

from rapid.campaign import run_campaign
from rapid.cli import main
from rapid.errors import ValidationError
from rapid.skills.bench import WALL_CLOCK_FIELDS, RemovalTrial, removal_trials

# taught-in poses, 2 fasteners per pack: the cheapest trials that still build a twin, a store and
# a session, teach, plan, unscrew and judge (about 2 s each)
TRIALS = dict(strategies=["taught"], trials=2, seed=3, max_parts=2)


def _lines(res) -> list[str]:
    """The result rows without the planning's wall and CPU times, measured where the trial ran
    (`WALL_CLOCK_FIELDS`); everything else, the simulated time included, is reproduced."""
    out = []
    for r in res.records:
        d = {k: v for k, v in r.result.items() if k not in WALL_CLOCK_FIELDS}
        out.append(json.dumps({"key": r.key, "result": d}, sort_keys=True))
    return out


def _sim_s(res) -> list[float]:
    return [r.result["sim_s"] for r in res.records]


def test_removal_trials_give_the_same_rows_serial_in_processes_and_on_ray():
    plan = removal_trials(**TRIALS)
    serial = run_campaign(plan, workers=1, progress=False)
    assert all(r.ok for r in serial.records), [r.error for r in serial.records]
    assert [r.result["n"] for r in serial.records] == [2, 2]
    procs = run_campaign(plan, workers=2, progress=False)
    assert _lines(procs) == _lines(serial)
    assert _sim_s(procs) == _sim_s(serial)
    pytest.importorskip("ray")
    on_ray = run_campaign(plan, workers=2, ray="", progress=False)
    assert _lines(on_ray) == _lines(serial)
    assert _sim_s(on_ray) == _sim_s(serial)


def test_the_bench_command_streams_and_resumes(tmp_path, capsys):
    results, rows = tmp_path / "c.jsonl", tmp_path / "rows.json"
    argv = [
        "bench",
        "removal",
        "--strategies",
        "taught",
        "--trials",
        "1",
        "--seed",
        "3",
        "--max-parts",
        "1",
        "--workers",
        "1",
        "--no-progress",
        "--results",
        str(results),
        "--json",
        str(rows),
    ]
    assert main(argv) == 0
    first = json.loads(rows.read_text())
    assert first[0]["strategy"] == "taught" and first[0]["trials"] == 1
    assert len(results.read_text().splitlines()) == 1
    capsys.readouterr()
    assert main(argv) == 0  # everything is in the file: nothing runs again
    assert "0 of 1 trials run" in capsys.readouterr().out
    assert json.loads(rows.read_text()) == first


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"strategy": "teleport"}, "strategy"),
        ({"hand_eye_deg": -0.1}, "hand_eye_deg"),
        ({"servo_gain": float("nan")}, "servo_gain"),
        ({"extension": "4in"}, "extension"),
        ({"max_attempts": 0}, "max_attempts"),
    ],
)
def test_bad_trial_configs_name_the_field(kw, field):
    with pytest.raises(ValidationError) as exc:
        RemovalTrial(**{"strategy": "servo", "seed": 0, **kw})
    assert exc.value.path == field


def test_bad_workers_is_refused_before_anything_runs(tmp_path):
    results = tmp_path / "c.jsonl"
    argv = [
        "bench",
        "removal",
        "--strategies",
        "taught",
        "--trials",
        "1",
        "--workers",
        "0",
        "--results",
        str(results),
    ]
    assert main(argv) == 2
    assert not results.exists()
