"""`rapid bench motion` at reduced size: rows, coverage, JSON, argument errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.kinematics import fk_tcp
from rapid.motion import MotionPlanner
from rapid.motion.bench import run_motion_bench, sample_pairs

SPEC = CellSpec.default()


def test_pairs_are_seeded_reachable_and_over_the_pack() -> None:
    mp = MotionPlanner(SPEC)
    a = sample_pairs(mp, 4, seed=2)
    b = sample_pairs(mp, 4, seed=2)
    c = sample_pairs(mp, 4, seed=3)
    for (qa, Ta), (qb, Tb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(qa, qb)
        np.testing.assert_array_equal(Ta, Tb)
    assert not np.allclose(a[0][1], c[0][1])
    top = SPEC.battery.placement.position.z + SPEC.battery.size_m[2]
    yaw_home = math.atan2(*fk_tcp(SPEC, SPEC.q_home())[[1, 0], 0])
    for q, T in a:
        assert mp.validity.state_ok(q)
        for p, R in ((fk_tcp(SPEC, q)[:3, 3], fk_tcp(SPEC, q)[:3, :3]), (T[:3, 3], T[:3, :3])):
            assert top + 0.05 - 1e-9 <= p[2] <= top + 0.35 + 1e-9
            assert abs(p[1]) <= 0.5 * SPEC.battery.size_m[1]
            assert R[2, 2] < -math.cos(math.radians(15.0)) + 1e-9  # socket down within 15 deg
        yaw = math.atan2(T[1, 0], T[0, 0])
        assert abs((yaw - yaw_home + math.pi) % (2 * math.pi) - math.pi) < math.radians(31.0)


def test_bench_rows_and_coverage() -> None:
    rows, details = run_motion_bench(SPEC, 3, seed=1, timeout_s=5.0)
    assert [r.planner for r in rows] == ["rrt", "corridor", "straight_line"]
    assert details["pairs"] == 3 and 0 <= details["solved_by_any"] <= 3
    for r in rows:
        assert 0.0 <= r.success_rate <= 1.0 and r.pairs == 3
        if r.solved:
            assert r.median_s > 0 and r.mean_s > 0 and r.tcp_path_m > 0 and r.duration_s > 0
        assert 0.0 <= details["coverage"][r.planner] <= 1.0
    row = rows[0].as_json()
    assert set(row) == {"planner", "success_rate", "mean_s", "median_s", "tcp_path_m", "duration_s"}


def test_cli_writes_the_json_rows(tmp_path, capsys) -> None:
    out = tmp_path / "motion.json"
    code = main(["bench", "motion", "--pairs", "2", "--seed", "5", "--json", str(out)])
    assert code == 0
    rows = json.loads(out.read_text())
    assert [r["planner"] for r in rows] == ["rrt", "corridor", "straight_line"]
    assert all(
        set(r) == {"planner", "success_rate", "mean_s", "median_s", "tcp_path_m", "duration_s"}
        for r in rows
    )
    text = capsys.readouterr().out
    assert "seed=5" in text and "straight_line" in text and "99.4 %" in text


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--pairs", "0"], "--pairs: must be >= 1"),
        (["--timeout", "-1"], "--timeout: must be > 0"),
        (["--yaw-deg", "200"], "--yaw-deg: must be in"),
    ],
)
def test_cli_rejects_bad_arguments(argv, match, capsys) -> None:
    assert main(["bench", "motion", *argv]) == 2
    assert match in capsys.readouterr().err
