"""The collision model: margins, clearance, the sweep bounds behind the segment checks."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rapid.cell.mjcf import PartGeom
from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError
from rapid.motion.collision import CollisionModel
from rapid.motion.validity import StateValidity

SPEC = CellSpec.default()


@pytest.fixture(scope="module")
def cm() -> CollisionModel:
    return CollisionModel(SPEC)


def _geom_points(cm: CollisionModel, q: np.ndarray) -> np.ndarray:
    """Robot geom centres and their bounding-sphere extremes along the geom axes, in world."""
    m, d = cm.model, cm.data
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    pts = []
    for g in cm._robot_geoms:
        R = d.geom_xmat[g].reshape(3, 3)
        r = m.geom_rbound[g]
        pts.append(d.geom_xpos[g])
        pts.extend(d.geom_xpos[g] + s * r * R[:, k] for k in range(3) for s in (-1, 1))
    return np.array(pts)


def test_home_is_free_and_clearance_agrees_with_the_margin(cm: CollisionModel) -> None:
    q = SPEC.q_home()
    assert cm.is_free(q)
    c = cm.clearance(q)
    assert c >= cm.margin_m
    rng = np.random.default_rng(3)
    agree = 0
    for q in rng.uniform(SPEC.q_lower, SPEC.q_upper, size=(60, 7)):
        clear = cm.clearance(q, max_distance_m=0.2)
        assert cm.in_collision(q) == (clear < cm.margin_m - 1e-9)
        agree += 1
        if cm.in_collision(q):
            names = {x.geom1 for x in cm.contacts(q)} | {x.geom2 for x in cm.contacts(q)}
            assert names, "a collision names its geoms"
    assert agree == 60


def test_a_pose_within_the_margin_counts_as_colliding() -> None:
    tight = CollisionModel(SPEC, margin_m=0.0)
    loose = CollisionModel(SPEC, margin_m=0.05)
    # home is free at 0 margin and within 5 cm of something (its closest pair).
    q = SPEC.q_home()
    clear = tight.clearance(q)
    assert 0.0 < clear < 0.05
    assert tight.is_free(q)
    assert loose.in_collision(q)


def test_the_margin_holds_for_multi_geom_bodies_too(cm: CollisionModel) -> None:
    """The socket 3 mm above the cover (both in bodies with several geoms) is within the 5 mm
    margin: MuJoCo's midphase must not cull the pair."""
    from rapid.kinematics import GantryIK, fk_tcp

    T = fk_tcp(SPEC, SPEC.q_home())
    T[2, 3] = SPEC.battery.placement.position.z + SPEC.battery.size_m[2] + 0.003
    q = GantryIK(SPEC).solve(T, SPEC.q_home()).q[0]
    pair = cm.closest_pair(q)
    assert {pair.geom1, pair.geom2} == {"tool_socket", "battery_cover"}
    assert pair.distance_m == pytest.approx(0.003, abs=1e-6)
    assert cm.in_collision(q)
    assert not CollisionModel(SPEC, margin_m=0.002).in_collision(q)


def test_parts_are_obstacles_unless_disabled() -> None:
    p_tcp = CollisionModel(SPEC).tcp_position(SPEC.q_home())
    part = PartGeom("pillar", (p_tcp[0], p_tcp[1], 0.86), radius_m=0.03, height_m=0.3)
    with_parts = CollisionModel(SPEC, [part])
    assert with_parts.in_collision(SPEC.q_home())
    assert any("part/pillar" in (c.geom1, c.geom2) for c in with_parts.contacts(SPEC.q_home()))
    ignored = CollisionModel(SPEC, [part], parts_collide=False)
    assert ignored.is_free(SPEC.q_home())


@pytest.mark.parametrize("scale", [1e-3, 0.05, 0.5])
def test_sweep_bounds_hold(cm: CollisionModel, scale: float) -> None:
    """No robot point moves further along a straight segment than the global and local bounds."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        q_a = rng.uniform(SPEC.q_lower, SPEC.q_upper)
        dq = rng.normal(size=7) * scale
        local = cm.local_lever_arms(q_a)
        bound_local = float(cm.sweep_bound(dq, local))
        bound_global = float(cm.sweep_bound(dq))
        assert bound_local <= bound_global + 1e-12
        p0 = _geom_points(cm, q_a)
        for t in np.linspace(0.1, 1.0, 10):
            moved = float(np.max(np.linalg.norm(_geom_points(cm, q_a + t * dq) - p0, axis=1)))
            assert moved <= t * bound_local + 1e-9


def test_measured_steps_bound_the_motion_between_samples(cm: CollisionModel) -> None:
    """Cut as `measured_steps` says, no geom point moves more than the resolution per part."""
    rng = np.random.default_rng(5)
    res = cm.resolution_m
    q0 = SPEC.q_home()
    path = q0 + np.cumsum(rng.normal(size=(12, 7)) * 0.01, axis=0)
    snaps = []
    for q in path:
        cm.data.qpos[:] = q
        mujoco.mj_kinematics(cm.model, cm.data)
        snaps.append(cm.pose_snapshot())
    X, R = (np.stack(x) for x in zip(*snaps, strict=True))
    steps = cm.measured_steps(X, R, np.diff(path, axis=0), res)
    for i, n in enumerate(steps):
        for k in range(n):
            a = path[i] + (k / n) * (path[i + 1] - path[i])
            b = path[i] + ((k + 1) / n) * (path[i + 1] - path[i])
            pa = _geom_points(cm, a)
            for t in np.linspace(0.0, 1.0, 6):
                pt = _geom_points(cm, a + t * (b - a))
                near = np.minimum(
                    np.linalg.norm(pt - pa, axis=1),
                    np.linalg.norm(pt - _geom_points(cm, b), axis=1),
                )
                assert float(near.max()) <= 0.5 * res + 1e-9


def test_a_segment_through_an_obstacle_is_rejected_though_its_ends_are_free(
    cm: CollisionModel,
) -> None:
    # Swing the shoulder lift from one side to the other: the arm passes through the table/pack.
    q_a = SPEC.q_home().copy()
    q_b = q_a.copy()
    q_b[3] += 2.6  # the elbow opens through the pack
    validity = StateValidity(cm)
    assert cm.is_free(q_a)
    mids = [q_a + t * (q_b - q_a) for t in np.linspace(0, 1, 41)]
    blocked = [not cm.is_free(q) for q in mids]
    assert any(blocked)
    # find a free far end, so only the interior collides
    free_ends = [i for i, b in enumerate(blocked) if not b and i > blocked.index(True)]
    if not free_ends:
        pytest.skip("no free configuration beyond the obstacle on this sweep")
    q_end = mids[free_ends[0]]
    assert not validity.segment_ok(q_a, q_end)
    assert not cm.path_free(np.stack([q_a, q_end]))
    seg, q_hit = cm.first_collision(np.stack([q_a, q_end]))
    assert seg == 0 and cm.in_collision(q_hit)


def test_bad_joint_vectors_are_rejected(cm: CollisionModel) -> None:
    with pytest.raises(KinematicsError, match="shape"):
        cm.in_collision(np.zeros(6))
    with pytest.raises(KinematicsError, match="NaN"):
        cm.clearance(np.full(7, np.nan))
    with pytest.raises(ValueError, match="margin_m"):
        CollisionModel(SPEC, margin_m=-1.0)
