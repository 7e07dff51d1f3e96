"""`rapid run --plan P` on packs other than the Ioniq 5, judged by the twin's truth
(`rapid bench packs`): the job follows the pack's outline and removes what it records."""

from __future__ import annotations

import json
from pathlib import Path

from rapid.cli import main
from rapid.plan.io import dumps_plan
from rapid.plan.templates import template
from rapid.run.packs_bench import PackTrial, pack_trial


def test_run_on_a_named_layout_removes_what_it_records(tmp_path: Path) -> None:
    plan = template("compact_stepped")
    path = tmp_path / "plan.json"
    path.write_text(dumps_plan(plan))
    row = pack_trial(PackTrial(str(path), seed=1, max_parts=3), out_dir=tmp_path / "run")
    assert row["steps"] == ["s01"] and row["fasteners"] == 3
    assert row["removed_by_robot"] + row["removed_by_operator"] == 3
    assert row["truth_removed"] >= row["removed_by_robot"]
    assert row["false_successes"] == 0
    assert row["tcp_samples"] > 100 and row["tcp_outside_envelope"] == 0
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["plan_id"] == plan.id  # the report counts the whole step: 3 of its 64
    assert report["fasteners"] == plan.step("s01").count() == 64


def test_bench_packs_refuses_an_unknown_pack_before_running(capsys) -> None:
    assert main(["bench", "packs", "compact_stepped", "leaf"]) == 2
    assert "'leaf' is no template" in capsys.readouterr().err
