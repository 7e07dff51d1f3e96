"""`Cell.solve` picks collision-free configurations: the IK's closest one often folds the forearm
onto the nut-runner (the paper's filters do not see the tool); the cell takes the nearest free one."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.errors import UnreachableError
from rapid.kinematics.fk import fk_tcp
from rapid.motion.collision import DEFAULT_MARGIN_M, CollisionModel
from rapid.skills.removal import task_pose


def _hover_poses(s, n: int):
    T_wb = s.spec.T_world_battery()
    out = []
    parts = [p for st in ("s01", "s02") for p in s.list_parts(step=st) if p.position_battery_m]
    for p in parts[:n]:
        c = T_wb[:3, :3] @ np.asarray(p.position_battery_m) + T_wb[:3, 3]
        T = task_pose(s.spec, c).copy()
        T[:3, 3] -= 0.05 * T[:3, 2]  # 5 cm above, along the approach
        out.append(T)
    return out


def test_solve_returns_the_nearest_free_configuration(twin_session):
    s = twin_session()
    cm = CollisionModel(s.spec, cover=False, parts_collide=False, margin_m=DEFAULT_MARGIN_M)
    ik = s.cell.ik()
    q = s.spec.q_home()
    avoided = 0
    for T in _hover_poses(s, 76):
        chosen = s.cell.solve(T, q)
        res = ik.solve(T, q)
        closest = res.q[int(np.argmin(res.joint_distance))]
        assert cm.is_free(chosen)
        np.testing.assert_allclose(fk_tcp(s.spec, chosen), T, atol=1e-9)
        # nothing nearer is free
        nearer = (
            res.joint_distance < res.joint_distance[np.flatnonzero((res.q == chosen).all(1))[0]]
        )
        assert not any(cm.is_free(qk) for qk in res.q[nearer])
        avoided += not cm.is_free(closest)
        q = chosen
    assert avoided >= 3  # the IK's closest choice would have collided on these (6 of 75)


def test_solve_refuses_when_every_solution_collides(twin_session):
    s = twin_session()
    # the real model with a margin no configuration can keep
    s.cell._collision = CollisionModel(s.spec, cover=False, parts_collide=False, margin_m=0.5)
    q_before = s.cell.arm.joint_positions().copy()
    [T] = _hover_poses(s, 1)
    with pytest.raises(UnreachableError, match="collide"):
        s.cell.move_to_pose(T)
    np.testing.assert_array_equal(s.cell.arm.joint_positions(), q_before)  # nothing moved
