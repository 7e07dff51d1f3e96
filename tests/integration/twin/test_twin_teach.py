"""Teaching on the twin: the twin's operator (`rapid.twin.teach.teach_twin`) and `rapid teach`,
on a twin cell with a real SQLite store."""

from __future__ import annotations

import io

import numpy as np
import pytest

from rapid.cli import main
from rapid.run.cells import twin_session
from rapid.skills.operator import ScriptedOperator
from rapid.store.store import Store
from rapid.twin.teach import teach_twin

IDS = ["s02.screw01", "s02.screw02", "s02.screw03"]


@pytest.fixture(autouse=True)
def _egl(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")


def test_the_twins_operator_teaches_poses_on_the_heads_and_skips_absent_parts(tmp_path) -> None:
    with twin_session(tmp_path / "t.sqlite", seed=3, operator=ScriptedOperator()) as s:
        assert teach_twin(s, [*IDS, "s02.no_such_part"], seed=1) == IDS
        truth = s.cell.extras["world"].ground_truth().parts
        T_wb = s.spec.T_world_battery()
        for pid in IDS:
            stored = s.store.part(pid)
            assert stored.part.source.value == "taught" and stored.pose is not None
            p_world = (T_wb @ stored.pose.matrix())[:3, 3]
            # the spec-model pose where the real socket sat on the head: off by the tool mount's
            # slack and the cell's kinematic error, a few millimetres
            assert np.linalg.norm(p_world - truth[pid].p_world) < 0.01
        events = s.store.events(kind="part.registered")
        assert {e.data["source"] for e in events} == {"taught"}
        assert {e.actor for e in events} == {"twin operator"}


@pytest.mark.parametrize("motion", ["direct", "planned"])
def test_teach_command_teaches_every_fastener_of_the_step(tmp_path, capsys, motion) -> None:
    # planned, on seed 2: a head whose candidate configurations can only be left by folding onto
    # the tool (screw17), and nuts 14-16 with no route from where the arm is (back to home)
    db = tmp_path / "t.sqlite"
    assert main(["teach", "--db", str(db), "--step", "s02", "--seed", "2", "--motion", motion]) == 0
    out = capsys.readouterr().out
    n_taught, n_all = (int(w) for w in out.split()[1:4:2])
    assert n_all >= 3 and n_taught == n_all  # every s02 fastener is within reach
    with Store.open(db) as st:
        taught = [e.part_id for e in st.events(kind="part.registered")]
    assert len(taught) == n_taught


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


def test_a_planned_pose_on_a_head_is_one_the_arm_can_lift_off(tmp_path) -> None:
    # pack seed 2, s02.screw17: among the IK's candidates on the head are configurations with
    # the forearm a millimetre from the nut-runner, whose every lift folds it onto the tool
    from rapid.twin.engagement import EngagementParams, taught_jog_target

    with twin_session(tmp_path / "t.sqlite", seed=2, operator=ScriptedOperator()) as s:
        s.cell.motion_mode = "planned"
        motion, world = s.cell.motion(), s.cell.extras["world"]
        params = s.cell.extras["load"].params or EngagementParams()
        T = taught_jog_target(world, "s02.screw17", params, np.random.default_rng(2))
        q_home = s.cell.arm.joint_positions()
        candidates = s.cell.ik().solve(T, q_home).q
        trapped = [
            q
            for q in candidates
            if motion.config_ok(q, resting=True)
            and not motion.config_ok(q)
            and motion.lift_off(q) is None
        ]
        assert trapped  # the choice matters here
        q = s.cell.solve(T)
        assert not any(np.allclose(q, t) for t in trapped)
        assert motion.lift_off(q) is not None
        s.cell.move_to_joints(q)  # down onto the head, and away from it again
        s.cell.move_to_joints(q_home)
        assert np.allclose(s.cell.arm.joint_positions(), q_home, atol=1e-6)
        assert teach_twin(s, ["s02.screw16", "s02.screw17", "s02.screw18"], seed=2) == [
            "s02.screw16",
            "s02.screw17",
            "s02.screw18",
        ]
