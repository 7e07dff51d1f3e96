"""`rapid run`: checks before anything is written, the dry run, and runs on the twin for the
template and an imported research-system plan."""

from __future__ import annotations

import hashlib
import json
import socket
from pathlib import Path

import numpy as np
import pytest

from rapid.cell.spec import CellSpec
from rapid.cli import main
from rapid.plan.io import dumps_plan, load_plan
from rapid.plan.templates import ioniq5
from rapid.run.cells import build_twin_cell
from rapid.run.dry_run import plan_job
from rapid.store.store import Store

ARPA = Path(__file__).parents[3] / "src/rapid/plan/data/arpa_ws_hyundai_ioniq_parts_list.json"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def arpa_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("arpa") / "plan.json"
    assert main(["plan", "import", "--format", "arpa", str(ARPA), "-o", str(out)]) == 0
    return out


def test_dry_run_plans_the_job_and_moves_nothing() -> None:
    spec = CellSpec.default()
    plan = ioniq5(spec)
    cell = build_twin_cell(spec, plan, seed=0)
    cell.motion_mode = "direct"  # every transfer a joint move: nothing refused but the envelope
    try:
        q0 = cell.arm.joint_positions().copy()
        world = cell.extras["world"]
        version = world.version
        job = plan_job(spec, plan, cell, steps=["s01", "s02"], strategy="servo_retry")
        assert np.array_equal(cell.arm.joint_positions(), q0)
        assert world.version == version
    finally:
        cell.close()
    planned = {s.id: s for s in job.steps}
    assert planned["s02"].planned == planned["s02"].parts == 68
    assert job.scan_views > 10 and job.scan_s > 0
    # a fastener without a pose is listed for the scan, never skipped in silence
    assert job.missing_poses == ["s01.large_screw08"]
    assert planned["s01"].planned + len(job.missing_poses) == planned["s01"].parts
    assert all(s.motion_s > 0 and s.unscrew_s > 0 for s in planned.values())
    assert not job.problems


def test_a_planned_dry_run_accounts_for_every_fastener() -> None:
    """With planned motion the dry run chooses tasks as the removal skills do (a free approach,
    a checked transfer): every fastener is planned, refused with the planner's reason (the job
    hands those to the operator) or missing its pose, none skipped in silence."""
    spec = CellSpec.default()
    plan = ioniq5(spec)
    cell = build_twin_cell(spec, plan, seed=0)
    assert cell.motion_mode == "planned"  # the default
    try:
        q0 = cell.arm.joint_positions().copy()
        job = plan_job(spec, plan, cell, steps=["s01", "s02"], strategy="servo_retry")
        assert np.array_equal(cell.arm.joint_positions(), q0)
    finally:
        cell.close()
    planned = {s.id: s for s in job.steps}
    assert planned["s02"].planned == planned["s02"].parts == 68
    refused = {r.part_id for r in job.refused}
    assert len(refused) == len(job.refused) and all(r.reason for r in job.refused)
    assert refused <= {p.id for st in plan.steps if st.id == "s01" for p in st.parts}
    n = planned["s01"].planned + len(refused) + len(job.missing_poses)
    assert n == planned["s01"].parts
    assert not job.problems


def test_dry_run_on_the_cli_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    args = ["run", "--dry-run", "--out", str(out), "--steps", "s03", "--no-progress"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "nothing moves" in text and "operator's step" in text
    assert not out.exists()


def test_dry_run_against_a_sim_cell_toml_leaves_the_store_as_it_was(tmp_path: Path, capsys) -> None:
    """`rapid run --cell cell.toml --dry-run --resume` on a job in progress: it connects (the
    simulators on their sockets), plans what is left and writes nothing to the store."""
    cell_toml = tmp_path / "cell.toml"
    cell_toml.write_text(CellSpec.default().to_toml())
    out = tmp_path / "run"
    args = ["--cell", str(cell_toml), "--out", str(out), "--steps", "s01", "--no-progress"]
    assert main(["run", *args, "--max-parts", "2"]) == 0
    db = out / "rapid.sqlite"
    before = _digest(db)
    capsys.readouterr()
    code = main(["run", *args, "--dry-run", "--resume"])
    text = capsys.readouterr().out
    assert "nothing moves, nothing is written" in text and "gantry" in text
    # the large screws no free approach reaches are refused (the job hands them to the
    # operator), and the exit code says so
    assert code == (1 if " refused" in text else 0)
    assert _digest(db) == before
    with Store.open(db, readonly=True) as store:
        assert len(store.runs()) == 1


def test_dry_run_lists_refused_motions(tmp_path: Path) -> None:
    """A fastener just below the envelope's ceiling passes the plan check, but its hover pose
    above it does not: the dry run lists it as refused, with the reason, and plans the rest."""
    spec = CellSpec.default()
    doc = json.loads(dumps_plan(ioniq5(spec)))
    part = doc["steps"][1]["parts"][0]
    ceiling_battery = spec.workspace.max.z - spec.battery.placement.position.z
    part["pose"]["position"]["z"] = ceiling_battery - 0.02
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(doc))
    plan = load_plan(path)
    cell = build_twin_cell(spec, plan, seed=0)
    try:
        job = plan_job(spec, plan, cell, steps=["s02"], strategy="taught")
    finally:
        cell.close()
    assert job.scan_views == 0  # taught poses: no scan
    (refused,) = job.refused
    assert refused.part_id == part["id"] and "envelope" in refused.reason
    assert sum(s.planned for s in job.steps) == 67


def test_plan_outside_the_envelope_is_refused_and_changes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert (
        main(["run", "--out", str(out), "--steps", "s01", "--max-parts", "1", "--no-progress"]) == 0
    )
    db = out / "rapid.sqlite"
    before = _digest(db)
    spec = CellSpec.default()
    doc = json.loads(dumps_plan(ioniq5(spec)))
    doc["steps"][0]["parts"][0]["pose"]["position"]["x"] = 9.0
    doc["steps"][0]["parts"][1]["pose"]["position"]["z"] = -3.0
    bad = tmp_path / "far.json"
    bad.write_text(json.dumps(doc))
    capsys.readouterr()
    code = main(["run", "--out", str(out), "--plan", str(bad), "--resume", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "2 part(s) of plan 'ioniq5' lie outside the cell's workspace envelope" in err
    assert doc["steps"][0]["parts"][0]["id"] in err and doc["steps"][0]["parts"][1]["id"] in err
    assert _digest(db) == before


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--steps", "s01,s99"], "s99 not in plan 'ioniq5'"),
        (["--steps", ","], "give at least one step id"),
        (["--strategy", "magic"], "invalid choice"),
        (["--max-parts", "0"], "--max-parts must be at least 1"),
        (["--console", "70000"], "--console PORT must be in [0, 65535]"),
        (["--resume"], "no plan in"),
    ],
)
def test_bad_requests_are_one_line_and_write_nothing(tmp_path, capsys, args, message) -> None:
    out = tmp_path / "run"
    try:
        code = main(["run", "--out", str(out), *args])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (out / "rapid.sqlite").exists()


def test_an_existing_job_is_not_overwritten(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert (
        main(["run", "--out", str(out), "--steps", "s01", "--max-parts", "1", "--no-progress"]) == 0
    )
    db = out / "rapid.sqlite"
    before = _digest(db)
    capsys.readouterr()
    assert main(["run", "--out", str(out), "--steps", "s01", "--no-progress"]) == 2
    assert "pass --resume to continue it, --fresh to start over" in capsys.readouterr().err
    assert _digest(db) == before


def test_malformed_plan_file_names_the_path(tmp_path: Path, capsys) -> None:
    doc = json.loads(dumps_plan(ioniq5(CellSpec.default())))
    doc["steps"][2]["actor"] = "wizard"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--plan", str(bad)]) == 2
    assert "steps[2].actor" in capsys.readouterr().err
    assert not out.exists()


def test_real_mode_with_no_devices_is_one_clear_line(tmp_path: Path, capsys) -> None:
    spec = CellSpec.default()
    cell_toml = tmp_path / "cell.toml"
    text = spec.to_toml().replace('mode = "sim"', 'mode = "real"')
    text = text.replace("port = 5020", f"port = {_free_port()}")
    cell_toml.write_text(text)
    out = tmp_path / "run"
    code = main(["run", "--cell", str(cell_toml), "--out", str(out), "--dry-run", "--steps", "s01"])
    err = capsys.readouterr().err
    assert code == 2
    assert "cannot reach the gantry at 127.0.0.1:" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_run_an_imported_research_plan_on_the_twin(tmp_path: Path, arpa_plan: Path) -> None:
    out = tmp_path / "run"
    code = main(
        ["run", "--plan", str(arpa_plan), "--out", str(out), "--max-parts", "3", "--no-progress"]
    )
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["plan_id"] == load_plan(arpa_plan).id
    (step,) = report["steps"]
    assert len(step["removed_by_robot"]) + len(step["removed_by_operator"]) == 3
    with Store.open(out / "rapid.sqlite", readonly=True) as store:
        removed = store.parts(state="removed")
        assert {p.id for p in removed} == set(step["removed_by_robot"]) | set(
            step["removed_by_operator"]
        )
        robot = {e.part_id for e in store.events(kind="part.removed")}
        assert robot == set(step["removed_by_robot"])
