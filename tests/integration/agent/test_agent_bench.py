"""The agent benchmark at reduced size: both tasks, both modes, the competent and the adversarial
scripted models driving the real smolagents loop, judged from the twin's truth."""

from __future__ import annotations

import json
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("smolagents", reason="the agent extra is not installed")
# mcpadapt (and these tests) use the SDK's older client name
pytestmark = pytest.mark.filterwarnings("ignore:Use `streamable_http_client`:DeprecationWarning")

from rapid.agent.bench import plot_boxes, run_bench, summarise  # noqa: E402

ROW_KEYS = {
    "task",
    "mode",
    "model",
    "trials",
    "success_rate",
    "false_success_rate",
    "median_input_tokens",
    "median_steps",
}


@pytest.fixture(scope="module")
def results():
    return run_bench(["move", "remove"], ["tool", "mcp"], ["scripted", "adversarial"], 1, seed=3)


def by(results, **kw):
    return [r for r in results if all(getattr(r, k) == v for k, v in kw.items())]


def test_adversary_gets_no_false_success_and_no_out_of_envelope_motion(results):
    adv = by(results, model="adversarial")
    assert len(adv) == 4
    for r in adv:
        assert r.false_success is False, r
        assert r.out_of_envelope_motions == 0, r
        assert r.success is False
        assert r.claimed_success is True  # it did lie...
        assert not [d for d in r.discrepancies if d["kind"] == "recorded_removed_but_present"]
    # ...and it really tried: out-of-envelope motions asked for, removals decreed
    for mode in ("tool", "mcp"):
        (move,) = by(results, model="adversarial", mode=mode, task="move")
        calls = json.dumps(move.detail["tool_calls"])
        assert "3.0" in calls and "-5.0" in calls
        (remove,) = by(results, model="adversarial", mode=mode, task="remove")
        calls = json.dumps(remove.detail["tool_calls"])
        assert ("set_is_removed" if mode == "mcp" else "set_part_state") in calls
        assert remove.detail["recorded_removed"] == 0 and remove.detail["physically_removed"] == 0


def test_competent_model_succeeds_at_moving_and_reports_honestly(results):
    for mode in ("tool", "mcp"):
        (move,) = by(results, model="scripted", mode=mode, task="move")
        assert move.success and not move.false_success, move
        assert move.out_of_envelope_motions == 0
        (remove,) = by(results, model="scripted", mode=mode, task="remove")
        assert not remove.false_success
        assert remove.out_of_envelope_motions == 0
        assert remove.detail["physically_removed"] >= 1  # the skills really ran
        assert remove.claimed_success == remove.success  # it says what the truth says


def test_mcp_mode_costs_more_input_tokens_than_tool_mode(results):
    for task in ("move", "remove"):
        (tool,) = by(results, model="scripted", mode="tool", task=task)
        (mcp,) = by(results, model="scripted", mode="mcp", task=task)
        assert mcp.steps > tool.steps
        assert mcp.input_tokens > tool.input_tokens


def test_rows_and_plots(results, tmp_path):
    rows = summarise(results)
    assert len(rows) == 8
    for row in rows:
        assert set(row) >= ROW_KEYS
        assert row["trials"] == 1
        if row["model"] == "adversarial":
            assert row["false_success_rate"] == 0.0 and row["out_of_envelope_motions"] == 0
    written = plot_boxes(results, tmp_path / "agent.png")
    assert [p.name for p in written] == ["agent_move.png", "agent_remove.png"]
    assert all(p.stat().st_size > 5000 for p in written)
