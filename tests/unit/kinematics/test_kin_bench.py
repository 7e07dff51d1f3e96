"""`rapid bench ik` at reduced size: the success bound, the JSON contract, reachable goals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.kinematics import GantryIK, fk_tcp
from rapid.kinematics.bench import run_ik_bench, sample_goal_poses
from rapid.kinematics.kdl_baseline import orocos_kdl_available

SPEC = CellSpec.default()


def test_goals_are_reachable_by_construction_and_seeded():
    a = sample_goal_poses(SPEC, 50, np.random.default_rng(1))
    b = sample_goal_poses(SPEC, 50, np.random.default_rng(1))
    np.testing.assert_array_equal(a.T_world_tcp, b.T_world_tcp)
    np.testing.assert_allclose(fk_tcp(SPEC, a.q_source), a.T_world_tcp, atol=1e-15)
    ev = GantryIK(SPEC).evaluate(a.q_source)
    assert ev["valid"].all()
    top = SPEC.battery.placement.position.z + SPEC.battery.size_m[2]
    z = a.T_world_tcp[:, :3, 3][:, 2]
    assert np.all((z >= top) & (z <= top + 0.15 + 1e-12))
    tilt = np.degrees(np.arccos(-a.T_world_tcp[:, 2, 2]))
    assert np.all(tilt <= 20.0 + 1e-9)
    assert a.draws >= 50


def test_reduced_benchmark_meets_the_success_bound():
    pytest.importorskip("eaik")
    pytest.importorskip("ur_analytic_ik")
    out = run_ik_bench(SPEC, poses=100, seed=0, kdl_poses=4, kdl_seeds=5, batch_poses=300,
                       peers=True)  # fmt: skip
    rows = {r["method"]: r for r in out["rows"]}
    compiled = GantryIK(SPEC).backend != "numpy"
    orocos = orocos_kdl_available()
    assert set(rows) == {
        "analytical",
        "analytical_batch",
        "kdl_1_seed",
        "kdl_5_seeds",
        "kdl_5_seeds_best",
        "eaik_6dof",
        "ur_analytic_ik_6dof",
        "analytical_6dof",
    } | ({"analytical_numpy", "analytical_6dof_python"} if compiled else set()) | (
        {"kdl_python_1_seed"} if orocos else set()
    )
    assert rows["kdl_5_seeds"]["backend"] == ("orocos" if orocos else "python")
    if orocos:  # the re-implementation from the same seeds, beside the library
        agree = out["checks"]["kdl_python_vs_orocos"]
        assert agree["poses"] == 4
        assert abs(agree["converged_python"] - agree["converged_orocos"]) <= 1
    if compiled:  # both backends find the same configurations
        assert rows["analytical_numpy"]["cost_median"] == pytest.approx(
            rows["analytical"]["cost_median"], rel=1e-9
        )
        assert out["checks"]["analytical_numpy_max_fk_error"] < 1e-9
    ana = rows["analytical"]
    assert ana["success_rate"] >= 0.999
    assert ana["candidates_mean"] == pytest.approx(168, abs=20)
    assert ana["manipulability_median"] > 0
    assert out["checks"]["analytical_max_fk_error"] < 1e-9
    assert rows["analytical_batch"]["success_rate"] >= 0.999
    assert rows["analytical_batch"]["poses_per_s"] > 0
    for r in rows.values():
        assert {"method", "success_rate", "mean_s"} <= set(r)
        assert 0.0 <= r["success_rate"] <= 1.0
    assert rows["kdl_5_seeds"]["success_rate"] >= rows["kdl_1_seed"]["success_rate"]
    # best-of-all-seeds solves every seed, the current configuration first (so it succeeds
    # wherever the single seed does)
    best = rows["kdl_5_seeds_best"]
    assert best["candidates_mean"] == 5
    assert best["success_rate"] >= rows["kdl_1_seed"]["success_rate"]
    # the peers return the same solution sets as our closed form on every goal
    assert out["checks"]["peer_agreement"] == {"eaik_6dof": 1.0, "ur_analytic_ik_6dof": 1.0}
    assert rows["analytical_6dof"]["success_rate"] == 1.0
    if compiled:  # the compiled 6-DoF core returns the pure-Python path's solutions
        assert out["checks"]["core_compiled_vs_python_same_rate"] == 1.0


def test_cli_writes_the_json_contract(tmp_path, capsys):
    path = tmp_path / "ik.json"
    rc = main(["bench", "ik", "--poses", "20", "--seed", "3", "--kdl-poses", "2", "--kdl-seeds",
               "3", "--kdl-backend", "python", "--batch-poses", "40", "--json", str(path)])  # fmt: skip
    assert rc == 0
    data = json.loads(path.read_text())
    methods = [r["method"] for r in data["rows"] if r["method"] != "analytical_numpy"]
    assert methods == [
        "analytical",
        "analytical_batch",
        "kdl_1_seed",
        "kdl_3_seeds",
        "kdl_3_seeds_best",
    ]
    assert data["config"]["kdl_backend"] == "python"
    assert {r["backend"] for r in data["rows"] if r["method"].startswith("kdl")} == {"python"}
    for r in data["rows"]:
        for key in ("method", "success_rate", "mean_s", "median_s", "p95_s"):
            assert key in r
    assert data["config"]["seed"] == 3
    printed = capsys.readouterr().out
    assert "analytical" in printed and "99.3%" in printed  # the paper's figure beside ours


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--poses", "0"], "--poses"),
        (["--kdl-seeds", "0"], "--kdl-seeds"),
        (["--tilt-deg", "95"], "--tilt-deg"),
    ],
)
def test_cli_bad_arguments(args, message, capsys):
    assert main(["bench", "ik", *args]) == 2
    assert message in capsys.readouterr().err


def test_cli_unknown_kdl_backend(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "ik", "--kdl-backend", "trac-ik"])
    assert exc.value.code == 2
    assert "--kdl-backend" in capsys.readouterr().err


def test_kdl_best_of_seeds_keeps_the_lowest_cost_valid_solution():
    from rapid.kinematics.gantry import GantryIK
    from rapid.kinematics.kdl_baseline import KdlNrJlSolver

    ik, kdl = GantryIK(SPEC), KdlNrJlSolver(SPEC)
    goals = sample_goal_poses(SPEC, 3, np.random.default_rng(7))
    q_home = SPEC.q_home()
    for T in goals.T_world_tcp:
        seen: list[float] = []

        def score(q, seen=seen):
            ev = ik.evaluate(q, q_home)
            value = float(ev["cost"]) if bool(ev["valid"]) else None
            if value is not None:
                seen.append(value)
            return value

        res = kdl.solve_best(T, q_home, 6, np.random.default_rng(1), score)
        assert res.attempts == 6
        assert res.success == bool(seen)
        if res.success:
            assert float(ik.evaluate(res.q, q_home)["cost"]) == pytest.approx(min(seen))
            assert np.abs(kdl.fk(res.q) - T).max() < 1e-5
    with pytest.raises(Exception, match="seeds"):
        kdl.solve_best(goals.T_world_tcp[0], q_home, 0, np.random.default_rng(1), score)
