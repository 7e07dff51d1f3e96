"""The post-check from the next fastener's view, on rendered frames of the twin: a head still in
place is never seen gone from there (the twin's camera mount and arm differ from the spec's, so
the two views' pose errors differ), a removed one is, and in a run the check saves the transfer
back to each fastener's own view."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.geometry import Pose
from rapid.skills.removal.target import Target
from rapid.skills.removal.verify import pre_check, seen_gone_from
from rapid.skills.results import Strategy
from rapid.twin.kinematic_error import ArmErrorConfig
from rapid.twin.world import PartState, WorldConfig

SEED = 1
# a wrist camera calibrated to ~1 deg per axis on an arm whose kinematics differ from the spec's
CONFIG = WorldConfig(hand_eye_sigma_m=0.001, hand_eye_sigma_rad=0.0175, arm_error=ArmErrorConfig())
# neighbours 4-11 cm apart, screws and nuts: (the one checked, the next one); screws 28-38 are
# the ones whose boss merges with the head in the first view
PAIRS = [
    ("s02.nut01", "s02.nut02"),
    ("s02.nut02", "s02.screw02"),
    ("s02.screw02", "s02.nut03"),
    ("s02.nut05", "s02.nut06"),
    ("s02.nut09", "s02.screw16"),
    ("s02.nut10", "s02.screw17"),
    ("s02.screw18", "s02.screw17"),
    ("s02.nut19", "s02.screw32"),
    ("s02.screw17", "s02.screw18"),
    ("s02.screw23", "s02.screw24"),
    ("s02.nut26", "s02.nut27"),
    ("s02.screw28", "s02.screw29"),
    ("s02.screw30", "s02.screw31"),
    ("s02.screw37", "s02.screw36"),
]


def _true_world(s, pid: str) -> np.ndarray:
    return s.cell.extras["world"].ground_truth().parts[pid].p_world


def test_a_head_in_place_is_never_seen_gone_from_the_next_view_and_a_removed_one_is(
    twin_session,
):
    s = twin_session(camera=True, seed=SEED, world_config=CONFIG)
    eye = s.skills().eye
    world = s.cell.extras["world"]
    looked, seen_gone = 0, 0
    for pid, nxt in PAIRS:
        target = Target(pid, _true_world(s, pid), "vision")
        pre_check(eye, target)  # the reference view, the head in place
        ref = target.reference
        assert ref is not None and ref.p_top_world is not None, pid
        target.wide = eye.wide_reference(ref.p_top_world)
        assert target.wide is not None, pid
        q_next = eye.prepare_view(_true_world(s, nxt))
        if not eye.sees(ref.p_top_world, q_next):
            continue
        assert seen_gone_from(eye, target, q_next) is None, pid  # still there: not gone
        world.set_part_state(pid, PartState.REMOVED)
        gone = seen_gone_from(eye, target, q_next)  # None: looked at again from its own view
        if gone is not None:
            assert gone.gone and "next fastener's view" in gone.detail
            seen_gone += 1
        looked += 1
    assert looked >= 8, looked  # most of these pairs are in view of each other
    assert seen_gone >= 0.75 * looked, (seen_gone, looked)


def test_without_a_wide_reference_or_out_of_view_the_arm_does_not_go_there(twin_session):
    s = twin_session(camera=True, seed=SEED)
    eye = s.skills().eye
    a, far = "s02.screw23", "s02.screw30"  # across the pack: not in one view
    target = Target(a, _true_world(s, a), "vision")
    pre_check(eye, target)
    q_far = eye.prepare_view(_true_world(s, far))
    q_now = s.cell.arm.joint_positions()
    assert seen_gone_from(eye, target, q_far) is None  # no wide reference yet
    target.wide = eye.wide_reference(target.reference.p_top_world)
    assert target.wide is not None and not eye.sees(target.reference.p_top_world, q_far)
    assert seen_gone_from(eye, target, q_far) is None  # out of that view's window
    np.testing.assert_array_equal(s.cell.arm.joint_positions(), q_now)  # never went there


def test_a_run_checks_from_the_next_view_and_skips_the_transfer_back(twin_session):
    s = twin_session(camera=True, seed=SEED)
    ids = ["s02.screw23", "s02.screw24", "s02.nut16", "s02.nut17"]
    T_wb_inv = np.linalg.inv(s.spec.T_world_battery())
    gt = s.cell.extras["world"].ground_truth().parts
    for pid in ids:
        T = T_wb_inv @ gt[pid].T_world_part
        s.store.register_part(pid, Pose.from_matrix(T), source="vision")
    outcomes = s.remove_parts(ids, Strategy.SERVO_RETRY)
    gt = s.cell.extras["world"].ground_truth().parts
    assert all(o.removed for o in outcomes), [o.attempts for o in outcomes]
    assert all(gt[pid].state == PartState.REMOVED for pid in ids)  # every removal is real
    details = [o.evidence.post_check.detail for o in outcomes]
    ahead = [d for d in details if "next fastener's view" in d]
    assert len(ahead) >= 2, details
    assert "next fastener's view" not in details[-1]  # the last one: no next, its own view
    # each next fastener's first view is where the check left the arm: no move there
    servo_views = [row for row in s.cell.motion_stats.log if row[0] == "servo view"]
    assert len(servo_views) <= len(ids) - len(ahead), [row[0] for row in s.cell.motion_stats.log]


@pytest.mark.parametrize("p", [(0.0, 0.0, 0.3), (0.05, -0.03, 0.31)])
def test_a_window_keeps_the_pixels_and_the_geometry_of_its_frame(p):
    from rapid.cell.spec import CellSpec
    from rapid.devices.interfaces import RGBDFrame
    from rapid.skills.removal.eye import deproject, window

    K = CellSpec.default().camera.intrinsics
    rng = np.random.default_rng(0)
    frame = RGBDFrame(
        rng.integers(0, 255, (K.height, K.width, 3), dtype=np.uint8),
        rng.uniform(0.3, 0.4, (K.height, K.width)).astype(np.float32),
        K,
        np.eye(4),
        0.0,
    )
    u, v = K.fx * p[0] / p[2] + K.cx, K.fy * p[1] / p[2] + K.cy
    win = window(frame, u, v, 96)
    assert win is not None and win.color.shape == (96, 96, 3)
    Kw = win.intrinsics
    uw, vw = Kw.fx * p[0] / p[2] + Kw.cx, Kw.fy * p[1] / p[2] + Kw.cy
    assert abs(uw - 47.5) <= 0.5 and abs(vw - 47.5) <= 0.5  # the point at the window's centre
    u0, v0 = round(K.cx - Kw.cx), round(K.cy - Kw.cy)  # the window's corner in the frame
    np.testing.assert_array_equal(win.color, frame.color[v0 : v0 + 96, u0 : u0 + 96])
    np.testing.assert_array_equal(win.depth_m, frame.depth_m[v0 : v0 + 96, u0 : u0 + 96])
    np.testing.assert_allclose(deproject(win, uw, vw, p[2]), p, atol=1e-9)
    assert window(frame, 10.0, v, 96) is None  # off the frame's edge: no window


def test_a_view_is_chosen_with_the_hover_that_follows_it(twin_session):
    # the view's configuration weighs the round trip to the hover above the seat it looks at:
    # a hover the arm reaches without the gantry saves the split's gantry-only phase
    from rapid.skills.removal.poses import camera_view_pose

    s = twin_session(camera=False, seed=0)
    s.cell.motion_mode = "planned"
    cell, motion = s.cell, s.cell.motion()
    eye = s.skills().eye
    hover_m = eye.hover_m
    assert hover_m == s.skills().approach.hover_m

    def cost(q0, q, T_hover):
        on = motion.transfer_estimate_s(q, cell.ik().solve(T_hover, q).q).min()
        return float(motion.transfer_estimate_s(q0, q[None])[0] + 2.0 * on)

    better = 0
    for pid in ["s02.screw03", "s02.screw04", "s02.nut05", "s02.screw06", "s02.screw07"]:
        p = _true_world(s, pid)
        T_plain, q_plain = camera_view_pose(cell, s.spec, eye.T_seat_view, p)
        T_view, q_then = camera_view_pose(cell, s.spec, eye.T_seat_view, p, hover_m=hover_m)
        np.testing.assert_allclose(T_view, T_plain)  # the same view, perhaps another arm pose
        T_hover = T_view @ np.linalg.inv(eye.T_seat_view)
        T_hover[:3, 3] -= hover_m * T_hover[:3, 2]
        q0 = cell.arm.joint_positions()
        c_then, c_plain = cost(q0, q_then, T_hover), cost(q0, q_plain, T_hover)
        assert c_then <= c_plain + 1e-9, (pid, c_then, c_plain)
        better += c_then < c_plain - 0.05
        cell.move_to_joints(q_then)
    assert better >= 1  # the choice matters on this row
