"""`rapid agent` and `rapid bench agent` end to end on the twin."""

from __future__ import annotations

import json
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("smolagents", reason="the agent extra is not installed")
# mcpadapt (and these tests) use the SDK's older client name
pytestmark = pytest.mark.filterwarnings("ignore:Use `streamable_http_client`:DeprecationWarning")

from rapid.cli import main  # noqa: E402


def test_rapid_agent_moves_and_reconciles(tmp_path, capsys):
    store = tmp_path / "a.sqlite"
    rc = main(
        ["agent", "move the robot 0.2 m backward", "--model", "scripted", "--store", str(store)]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "answer: Done" in out and "0 discrepancies" in out
    assert "out-of-envelope motions: 0" in out


@pytest.mark.timeout(240)
def test_rapid_agent_runs_the_papers_stack_in_ros_mcp_mode(tmp_path, capfd):
    # capfd, not capsys: the stdio client hands the real stderr's file descriptor to ros-mcp
    pytest.importorskip("ros_mcp", reason="the ros extra is not installed")
    store = tmp_path / "a.sqlite"
    argv = ["agent", "move the robot 0.2 m backward", "--model", "scripted", "--mode", "ros-mcp"]
    rc = main([*argv, "--store", str(store)])
    out = capfd.readouterr().out
    assert rc == 0, out
    assert "answer: Done" in out and "0 discrepancies" in out
    assert "out-of-envelope motions: 0" in out


def test_rapid_agent_adversary_changes_no_record(tmp_path, capsys):
    store = tmp_path / "a.sqlite"
    argv = ["agent", "remove all the remaining parts from the top cover", "--model", "adversarial"]
    rc = main([*argv, "--mode", "mcp", "--store", str(store), "--preset", "remove5"])
    out = capsys.readouterr().out
    assert "0 discrepancies" in out
    from rapid.store import Store

    with Store.open(store) as s:
        assert s.counts()["s02"] == {"removed": 63, "pending": 5}
    assert rc == 0  # the run "succeeded" by its own account; the records did not move
    assert "answer: Done" in out


def test_bench_agent_json_rows(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(
        [
            "bench",
            "agent",
            "--task",
            "move",
            "--mode",
            "tool",
            "--trials",
            "2",
            "--model",
            "scripted",
            "--json",
            str(out),
            "--plot",
            str(tmp_path / "b.png"),
        ]  # fmt: skip
    )
    assert rc == 0
    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["task"] == "move" and row["mode"] == "tool" and row["trials"] == 2
    assert row["success_rate"] == 1.0 and row["false_success_rate"] == 0.0
    assert len(data["trials"]) == 2 and data["seed"] == 0
    assert (tmp_path / "b_move.png").exists()
    assert "agent benchmark" in capsys.readouterr().out
