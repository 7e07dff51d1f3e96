"""`rapid bench tsp`: the instance, the rows, the command line (at reduced size)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.kinematics.fk import fk_tcp
from rapid.sequencing.bench import N_TOP_COVER, run_tsp_bench, top_cover_fasteners, tsp_instance

ROW_KEYS = {"solver", "tour_m", "gap_to_best", "solve_s", "default"}


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


def test_instance_is_the_top_cover_fasteners_from_home(spec: CellSpec) -> None:
    inst = tsp_instance(N_TOP_COVER, seed=0, spec=spec)
    assert inst.p_world_tasks.shape == (68, 3)
    np.testing.assert_allclose(inst.T_world_tasks, top_cover_fasteners(spec))
    assert np.allclose(inst.T_world_tasks[:, :3, 2], [0.0, 0.0, -1.0], atol=0.2)  # TCP z down
    np.testing.assert_allclose(inst.p_world_depot, fk_tcp(spec, spec.q_home())[:3, 3])
    assert np.all(spec.workspace.contains(inst.p_world_tasks))


def test_smaller_n_is_a_seeded_subset_larger_n_random_points_over_the_cover(spec: CellSpec) -> None:
    fasteners = top_cover_fasteners(spec)[:, :3, 3]
    sub = tsp_instance(20, seed=3, spec=spec).p_world_tasks
    assert sub.shape == (20, 3)
    assert all(np.any(np.all(np.isclose(fasteners, p), axis=1)) for p in sub)
    np.testing.assert_array_equal(sub, tsp_instance(20, seed=3, spec=spec).p_world_tasks)
    assert not np.array_equal(sub, tsp_instance(20, seed=4, spec=spec).p_world_tasks)
    big = tsp_instance(100, seed=0, spec=spec).p_world_tasks
    p_battery = big - spec.T_world_battery()[:3, 3]
    length, width, _ = spec.battery.size_m
    assert np.all(np.abs(p_battery[:, 0]) <= length / 2)
    assert np.all(np.abs(p_battery[:, 1]) <= width / 2)


def test_rows_rank_the_solvers_against_the_best_tour(spec: CellSpec) -> None:
    inst, rows = run_tsp_bench(
        15, 0, repeats=2, ortools_limits_s=(0.05,), best_s=0.1, best_lkh_runs=2, spec=spec
    )
    assert [r["solver"] for r in rows] == ["lkh", "ortools", "nearest", "best_known"]
    assert all(r.keys() >= ROW_KEYS for r in rows)
    best = rows[-1]["tour_m"]
    assert all(r["tour_m"] >= best - 1e-12 and r["gap_to_best"] >= -1e-12 for r in rows)
    assert [r["default"] for r in rows] == [True, False, False, False]
    by = {r["solver"]: r for r in rows}
    assert by["lkh"]["gap_to_best"] <= 0.005
    assert by["nearest"]["tour_m"] >= by["lkh"]["tour_m"]
    assert by["ortools"]["solve_s"] >= 0.05 * 0.9  # guided local search uses its whole budget
    assert rows[-1]["proven_optimal"] is True  # the integer program closes 15 tasks at once


def test_cli_writes_json_rows(tmp_path, capsys) -> None:
    out = tmp_path / "tsp.json"
    argv = ["bench", "tsp", "--n", "12", "--seed", "1", "--repeats", "1"]
    argv += ["--ortools-limits", "0.05", "--best-s", "0.1", "--best-lkh-runs", "2"]
    assert main([*argv, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert {r["solver"] for r in rows} == {"lkh", "ortools", "nearest", "best_known"}
    assert all(r.keys() >= ROW_KEYS for r in rows)
    assert sum(r["default"] for r in rows) == 1
    assert "seed=1" in capsys.readouterr().out


@pytest.mark.parametrize(
    "bad",
    [["--n", "0"], ["--repeats", "0"], ["--best-s", "0"], ["--ortools-limits", "-1"]],
)
def test_cli_rejects_bad_arguments(bad: list[str], capsys) -> None:
    assert main(["bench", "tsp", *bad]) == 2
    assert "error:" in capsys.readouterr().err


def test_default_solver_orders_the_68_cover_fasteners_within_half_a_percent(spec: CellSpec) -> None:
    from rapid.sequencing import order_tasks
    from rapid.sequencing.certify import optimal_route_milp

    inst = tsp_instance(N_TOP_COVER, seed=0, spec=spec)
    result = order_tasks(inst.p_world_tasks, spec.q_home(), spec=spec)
    optimum = optimal_route_milp(inst.matrix(), time_limit_s=30.0)
    assert optimum is not None
    assert result.length <= 1.005 * optimum[1]
    assert result.solve_s < 2.0  # the bench records <= 0.2 s; a loaded CI machine gets slack
