"""The servo's desired feature from a reference image: recorded on the first seated socket, it
cancels a hand-eye calibration error (and the arm's kinematic error) that the nominal s* cannot,
on rendered frames of a twin whose camera mount and arm differ from the spec's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rapid.geometry import Pose
from rapid.skills.results import Strategy
from rapid.twin.kinematic_error import ArmErrorConfig
from rapid.twin.world import PartState, WorldConfig

A, B = "s02.screw01", "s02.screw02"
SEED = 1
# a poorly calibrated wrist camera: ~0.7 deg per axis shifts the view's aim by several mm
CONFIG = WorldConfig(hand_eye_sigma_m=0.0, hand_eye_sigma_rad=0.012, arm_error=ArmErrorConfig())


def _register_true(s, pids):
    """Vision poses at the true heads (the scan's estimate, without the scan's cost)."""
    T_wb = s.spec.T_world_battery()
    for pid in pids:
        T = s.cell.extras["world"].ground_truth().parts[pid].T_world_part
        s.store.register_part(pid, Pose.from_matrix(np.linalg.inv(T_wb) @ T), source="vision")


def _lateral_at_contact_m(s) -> float:
    """Ground truth: how far the socket's tip landed from the head's axis (the engagement
    model's assessment when the motor started)."""
    return float(s.cell.extras["load"].contact.lateral_m)


def test_reference_image_cancels_the_hand_eye_error(twin_session):
    # nominal s*: the servo converges onto where the mis-calibrated camera says the head is
    s1 = twin_session(camera=True, seed=SEED, world_config=CONFIG, name="nominal")
    _register_true(s1, [B])
    k1 = s1.skills()
    k1.servo_params = dataclasses.replace(k1.servo_params, use_reference=False)
    [o1] = s1.remove_parts([B], Strategy.SERVO)
    nominal_m = _lateral_at_contact_m(s1)
    assert nominal_m > 0.003, nominal_m  # the hand-eye error is several mm at the head
    assert k1.servo_reference is None

    # with a reference recorded on A (the retries find its seat), B is servoed onto its axis
    s2 = twin_session(camera=True, seed=SEED, world_config=CONFIG, name="reference")
    _register_true(s2, [A, B])
    k2 = s2.skills()
    [oa] = s2.remove_parts([A], Strategy.SERVO_RETRY)
    assert oa.removed, oa.attempts
    ref = k2.servo_reference
    assert ref is not None and ref.part_id == A
    assert abs(ref.h_camera[2] - k2.servo_params.standoff_m) < 0.01
    # the reference's s* is off the image centre by the hand-eye error (the nominal s* is 0)
    assert np.linalg.norm(ref.s_star) * 615.0 > 3.0
    [ob] = s2.remove_parts([B], Strategy.SERVO)
    reference_m = _lateral_at_contact_m(s2)
    assert reference_m < 0.0012, reference_m
    assert reference_m < nominal_m / 3
    assert ob.removed and ob.n_attempts == 1, ob.attempts
    world = s2.cell.extras["world"]
    assert world.ground_truth().parts[B].state == PartState.REMOVED


def test_a_resumed_session_starts_with_the_saved_reference(twin_session, tmp_path):
    from rapid.cell.spec import CellSpec
    from rapid.run.twin_cell import build_twin_cell
    from rapid.skills.operator import ScriptedOperator
    from rapid.skills.removal import SERVO_REFERENCE_EVENT
    from rapid.skills.session import CellSession
    from rapid.store.store import Store

    s1 = twin_session(camera=True, seed=SEED, world_config=CONFIG, name="first")
    _register_true(s1, [A, B])
    k1 = s1.skills()
    [oa] = s1.remove_parts([A], Strategy.SERVO_RETRY)
    assert oa.removed, oa.attempts
    ref = k1.servo_reference
    saved = s1.store.events(kind=SERVO_REFERENCE_EVENT)
    assert ref is not None and [e.part_id for e in saved] == [A]

    # the run stops; a new session (a new cell) opens the same store and plan
    spec = CellSpec.default()
    store = Store.open(tmp_path / "first.sqlite")
    pid = store.plan_ids()[0]
    cell = build_twin_cell(spec, store.export_plan(pid), seed=SEED, with_camera=True,
                           world_config=CONFIG)  # fmt: skip
    with CellSession(spec, store, cell, operator=ScriptedOperator(), plan_id=pid,
                     owns_store=True) as s2:  # fmt: skip
        k2 = s2.skills()
        assert k2.servo_reference is not None and k2.servo_reference.part_id == A
        np.testing.assert_allclose(k2.servo_reference.h_camera, ref.h_camera)
        np.testing.assert_allclose(k2.servo_reference.T_world_seat, ref.T_world_seat)
        [ob] = s2.remove_parts([B], Strategy.SERVO)
        assert _lateral_at_contact_m(s2) < 0.0012  # servoed with the saved s*, not the nominal
        assert ob.removed and ob.n_attempts == 1, ob.attempts
        assert len(store.events(kind=SERVO_REFERENCE_EVENT)) == 1  # nothing recorded again


def test_a_saved_reference_that_does_not_parse_is_ignored(twin_session):
    from rapid.skills.removal import SERVO_REFERENCE_EVENT, RemovalSkills

    s = twin_session(name="bad")
    good = {"part_id": A, "h_camera": [0.001, 0.0, 0.1], "T_world_seat": np.eye(4).tolist()}
    s.store.append_event(SERVO_REFERENCE_EVENT, good, plan_id="another-pack")
    assert RemovalSkills(s).servo_reference is None  # another plan's reference is not this one's
    s.store.append_event(SERVO_REFERENCE_EVENT, {"part_id": A, "h_camera": [0.0, 0.0]},
                         plan_id=s.plan_id)  # fmt: skip
    assert RemovalSkills(s).servo_reference is None
    s.store.append_event(SERVO_REFERENCE_EVENT, {"part_id": A, "h_camera": [0.0, 0.0, -0.1],
                         "T_world_seat": np.eye(4).tolist()}, plan_id=s.plan_id)  # fmt: skip
    assert RemovalSkills(s).servo_reference is None  # behind the camera
    s.store.append_event(SERVO_REFERENCE_EVENT, good, plan_id=s.plan_id)
    ref = RemovalSkills(s).servo_reference
    assert ref is not None and ref.part_id == A and ref.s_star[0] == pytest.approx(0.01)


def test_a_servo_that_locks_onto_a_neighbours_head_does_not_work_on_it(twin_session):
    # A's estimate 8 mm from B's head (157 mm from its own): the servo converges onto B's. The
    # attempt must not seat, unscrew or credit B under A's name (without the check the socket
    # seated on B and loosened it)
    s = twin_session(camera=True, seed=SEED)
    gt = s.cell.extras["world"].ground_truth().parts
    pa, pb = gt[A].p_world, gt[B].p_world
    T_wb_inv = np.linalg.inv(s.spec.T_world_battery())
    T_b = gt[B].T_world_part
    T_a = T_b.copy()
    T_a[:3, 3] = pb + 0.008 * (pa - pb) / np.linalg.norm(pa - pb)
    s.store.register_part(B, Pose.from_matrix(T_wb_inv @ T_b), source="vision")
    s.store.register_part(A, Pose.from_matrix(T_wb_inv @ T_a), source="vision")
    (out,) = s.remove_parts([A], Strategy.SERVO)
    gt = s.cell.extras["world"].ground_truth().parts
    assert not out.removed
    assert "nearer it than this fastener's estimate" in out.attempts[0].detail
    assert B in out.attempts[0].detail
    assert gt[B].state == PartState.FASTENED  # B untouched
    assert gt[A].state == PartState.FASTENED
