"""`rapid run --motion planned`: the main job's motions planned and collision-checked, counted from
what the twin arm executed (not from what was planned); the same audit of direct motion finds the
collisions planned motion avoids, so the count is no check that cannot fail."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rapid.cli import main


def _run(out: Path, *extra: str) -> dict:
    argv = ["run", "--out", str(out), "--steps", "s02", "--max-parts", "2", "--no-progress"]
    assert main([*argv, "--no-record", *extra]) == 0
    return json.loads((out / "report.json").read_text())


@pytest.mark.timeout(900)
def test_planned_motion_removes_fasteners_with_no_collision(tmp_path: Path) -> None:
    report = _run(tmp_path / "planned", "--motion", "planned")
    (step,) = report["steps"]
    assert len(step["removed_by_robot"]) == 2
    motion = report["motion"]
    assert motion["mode"] == "planned"
    assert motion["audited_motions"] > 20 and motion["audited_samples"] > 1000
    assert motion["collisions"] == 0, motion["collision_pairs"]
    assert motion["allowed_samples"] > 0  # the socket on its seated fastener: allowed, counted
    assert motion["planned_motions"] > 0 and motion["plan_ms_median"] > 0
    assert "not collision-checked" not in (tmp_path / "planned" / "report.md").read_text()


@pytest.mark.timeout(900)
def test_the_same_audit_of_direct_motion_counts_collisions(tmp_path: Path) -> None:
    report = _run(tmp_path / "direct", "--motion", "direct", "--audit")
    motion = report["motion"]
    assert motion["mode"] == "direct" and motion["planned_motions"] == 0
    assert motion["plan_ms_median"] is None and motion["plan_ms_per_part_median"] is None
    assert motion["collisions"] > 0  # the forearm on the tool's body, and more (docs/motion.md)
    assert "not collision-checked" in (tmp_path / "direct" / "report.md").read_text()
