"""The collision audit: colliding motions are counted by pair with their depth, free ones are not,
the 5 mm resampling finds a thin obstacle a coarse sampling misses, and the socket on its seated
fastener in force mode is the only contact allowed."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.cell.mjcf import PartGeom
from rapid.cell.spec import CellSpec
from rapid.kinematics.fk import fk_tcp
from rapid.motion.audit import (
    AuditingArm,
    ExecutedMotion,
    MotionKind,
    audit_trajectories,
)
from rapid.motion.collision import CollisionModel

# From the demo's record: the forearm folded onto the nut-runner, its extension through the tube.
Q_FOLDED = np.array([0.5731, 2.9747, -1.9605, -1.3758, 3.3363, -4.1134, 1.7802])


@pytest.fixture(scope="module")
def spec() -> CellSpec:
    return CellSpec.default()


def test_a_motion_through_the_folded_forearm_is_counted_by_pair_with_its_depth(spec):
    q0 = spec.q_home()
    report = audit_trajectories(spec, [np.stack([q0, Q_FOLDED])], margin_m=0.0, cover=False)
    assert report.motions == 1 and report.flagged_motions == 1
    assert report.flagged_samples >= 1 and report.colliding_samples >= 1
    pair = report.by_pair[("link3_forearm", "tool_extension")]
    assert pair.motions == 1 and pair.worst_m < -0.05  # the extension runs through the tube
    deepest = -min(s.worst_m for s in report.by_pair.values())
    assert report.penetration_worst_m == pytest.approx(deepest)
    assert report.penetration_median_m > 0
    assert report.samples > 2  # resampled between the two vertices


def test_a_free_motion_is_not_counted(spec):
    q0 = spec.q_home()
    q1 = q0.copy()
    q1[0] += 0.5  # along the rail, the arm as at home
    report = audit_trajectories(spec, [np.stack([q0, q1])], margin_m=0.005, cover=True)
    assert report.motions == 1 and report.samples >= 100  # 0.5 m of gantry at <= 5 mm
    assert report.flagged_motions == 0 and report.flagged_samples == 0
    assert report.by_pair == {} and report.penetration_worst_m == 0.0


def test_resampling_at_5_mm_catches_a_thin_obstacle_a_coarse_sampling_misses(spec):
    q0 = spec.q_home()
    q1 = q0.copy()
    q1[0] += 0.3
    tip = 0.6 * fk_tcp(spec, q0)[:3, 3] + 0.4 * fk_tcp(spec, q1)[:3, 3]
    # a 4 mm rod standing in the socket's path, 30 mm from the move's midpoint
    rod = PartGeom("rod", (float(tip[0]), float(tip[1]), float(tip[2] - 0.05)), 0.002, 0.1)
    kw = dict(margin_m=0.0, cover=True, parts=[rod])
    model = CollisionModel(spec, [rod], margin_m=0.0)
    assert model.is_free(q0) and model.is_free(q1)
    fine = audit_trajectories(spec, [np.stack([q0, q1])], **kw)
    coarse = audit_trajectories(spec, [np.stack([q0, q1])], resolution_m=0.2, **kw)
    assert fine.flagged_motions == 1 and ("part/rod", "tool_socket") in fine.by_pair
    assert coarse.flagged_motions == 0 and coarse.samples <= 3


def _seat(spec):
    """A fastener under the socket and the descent onto it (2 mm into its head, the force mode's
    push)."""
    q_above = spec.q_home()
    T = fk_tcp(spec, q_above)
    z = T[:3, 2]
    assert z[2] < -0.99  # the socket points down at home
    head_top = T[:3, 3] + 0.01 * z  # 1 cm below the tip
    screw = PartGeom("screw", tuple(float(v) for v in head_top - [0, 0, 0.012]), 0.012, 0.012)
    from rapid.kinematics.gantry import GantryIK

    T_down = T.copy()
    T_down[:3, 3] = head_top + 0.002 * z
    q_down = GantryIK(spec).solve(T_down, q_above).best
    return screw, q_above, q_down


def test_the_socket_on_its_seated_fastener_in_force_mode_is_allowed_and_said_so(spec):
    screw, q_above, q_down = _seat(spec)
    descent = ExecutedMotion(MotionKind.FORCE_DESCENT, np.stack([q_above, q_down]), "test")
    hold = ExecutedMotion(MotionKind.FORCE_HOLD, np.stack([q_down, q_down + 1e-4]), "test")
    report = audit_trajectories(spec, [descent, hold], margin_m=0.0, parts=[screw])
    assert report.allowed_samples >= 2 and report.flagged_samples == 0
    # the same contact outside force mode is a collision
    moved = ExecutedMotion(MotionKind.TRAJECTORY, np.stack([q_above, q_down]), "test")
    report = audit_trajectories(spec, [moved], margin_m=0.0, parts=[screw])
    assert report.allowed_samples == 0 and report.flagged_samples >= 1
    assert ("part/screw", "tool_socket") in report.by_pair
    # and so is every contact when the allowance is off
    report = audit_trajectories(spec, [descent], margin_m=0.0, parts=[screw], allowed=False)
    assert report.allowed_samples == 0 and report.flagged_samples >= 1


def test_a_neighbouring_fastener_touched_in_force_mode_is_counted(spec):
    screw, q_above, q_down = _seat(spec)
    tip = fk_tcp(spec, q_down)[:3, 3]
    # a second head 25 mm aside, under the socket's rim: the socket may touch only its own
    other = PartGeom("other", (float(tip[0] + 0.025), float(tip[1]), screw.p_world[2]), 0.012, 0.03)
    descent = ExecutedMotion(MotionKind.FORCE_DESCENT, np.stack([q_above, q_down]), "test")
    report = audit_trajectories(spec, [descent], margin_m=0.0, parts=[screw, other])
    assert ("part/other", "tool_socket") in report.by_pair
    assert ("part/screw", "tool_socket") not in report.by_pair


def _tip_at(spec, q_from, p):
    from rapid.kinematics.gantry import GantryIK

    T = fk_tcp(spec, q_from)
    T[:3, 3] = p
    return GantryIK(spec).solve(T, q_from).best


def test_an_approach_ending_within_the_margin_of_the_fastener_it_then_seats_on_is_allowed(spec):
    screw, q_above, q_down = _seat(spec)
    z = fk_tcp(spec, q_above)[:3, 2]
    head_top = fk_tcp(spec, q_down)[:3, 3] - 0.002 * z
    q_start = _tip_at(spec, q_above, head_top - 0.04 * z)
    q_near = _tip_at(spec, q_above, head_top - 0.003 * z)  # 3 mm above: inside a 5 mm margin
    approach = ExecutedMotion(MotionKind.LINEAR, np.stack([q_start, q_near]), "move_linear")
    descent = ExecutedMotion(MotionKind.FORCE_DESCENT, np.stack([q_near, q_down]), "test")
    kw = dict(margin_m=0.005, cover=False, parts=[screw])
    report = audit_trajectories(spec, [approach, descent], **kw)
    assert report.allowed_approach >= 1 and report.flagged_samples == 0
    # the same line followed by no descent onto that fastener (it goes back up) is counted
    moved = ExecutedMotion(MotionKind.TRAJECTORY, np.stack([q_near, q_start]), "test")
    report = audit_trajectories(spec, [approach, moved], **kw)
    assert report.allowed_approach == 0 and report.flagged_indices == [0, 1]
    # an approach that runs into the head (not a descent's contact) counts, allowance or not
    into = ExecutedMotion(MotionKind.LINEAR, np.stack([q_start, q_down]), "move_linear")
    report = audit_trajectories(spec, [into, descent], **kw)
    assert report.colliding_samples >= 1 and 0 in report.flagged_indices
    report = audit_trajectories(spec, [approach, descent], allowed=False, **kw)
    assert report.allowed_approach == 0 and report.flagged_samples >= 1


def test_bad_arguments_are_refused(spec):
    with pytest.raises(ValueError, match="resolution_m"):
        audit_trajectories(spec, [], resolution_m=0.0)
    with pytest.raises(ValueError, match="finite"):
        ExecutedMotion(MotionKind.JOINT, np.full((2, 7), np.nan), "test")
    with pytest.raises(TypeError, match="wraps an Arm"):
        AuditingArm(object())  # type: ignore[arg-type]
