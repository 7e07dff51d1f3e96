"""`rapid teach` and `rapid bench removal` through the CLI (reduced size)."""

from __future__ import annotations

import io
import json

import pytest

from rapid.cli import main
from rapid.store.store import Store


@pytest.fixture(autouse=True)
def _egl(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")


def test_teach_jog_records_a_taught_pose_and_refuses_the_envelope(tmp_path, monkeypatch, capsys):
    db = tmp_path / "t.sqlite"
    monkeypatch.setattr("sys.stdin", io.StringIO("x 0.02\nz -0.5\nrecord s02.screw01\nquit\n"))
    assert main(["teach", "--db", str(db), "--jog"]) == 0
    out = capsys.readouterr().out
    assert "refused" in out and "outside the workspace envelope" in out
    with Store.open(db) as st:
        p = st.part("s02.screw01")
        assert p.part.source.value == "taught" and p.pose is not None
        assert st.events(kind="part.registered")[0].data["source"] == "taught"


def test_bench_removal_json_rows(tmp_path, capsys):
    out = tmp_path / "rows.json"
    rc = main(["bench", "removal", "--strategies", "taught", "--trials", "1", "--max-parts", "3",
               "--json", str(out)])  # fmt: skip
    assert rc == 0
    [row] = json.loads(out.read_text())
    assert {"strategy", "trials", "success_rate", "cover_min", "false_attempts"} <= set(row)
    assert row["strategy"] == "taught" and row["trials"] == 3
    assert row["duplicates"] == 0 and row["false_success"] == 0
    assert 0 < row["cover_min"] < 2
    assert "seed 0" in capsys.readouterr().out


def test_bench_removal_rejects_unknown_strategy(capsys):
    assert main(["bench", "removal", "--strategies", "magic"]) == 2
    assert "unknown strategies" in capsys.readouterr().err
