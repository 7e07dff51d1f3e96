"""Engagement physics: capture radius, tilt / cam-out, stall, and the current the skill senses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.cell.spec import EXTENSION_LENGTHS_M, CellSpec
from rapid.devices.interfaces import Direction
from rapid.plan.templates import ioniq5
from rapid.skills.results import Signature
from rapid.skills.unscrew import UnscrewParams, judge_current
from rapid.twin.engagement import (
    ContactKind,
    EngagementParams,
    SocketLoad,
    TwinNutRunner,
    assess_contact,
    capture_radius_m,
)
from rapid.twin.world import PartState, World, WorldConfig

SPEC = CellSpec.default()
PART = "s02.screw01"


@pytest.fixture(scope="module")
def plan():
    return ioniq5(SPEC)


def _world(plan, **states):
    return World.from_plan(SPEC, plan, seed=3, config=WorldConfig.exact(states=states))


def _socket_over(world, part_id, dx=0.0, dy=0.0, tilt=0.0):
    p = world.ground_truth().parts[part_id].T_world_part
    T = np.eye(4)
    c, s = math.cos(tilt), math.sin(tilt)
    # socket down (tcp z = -world z), tilted about world x by `tilt`
    T[:3, :3] = np.array([[1, 0, 0], [0, -c, s], [0, -s, -c]], dtype=float)
    T[:3, 3] = p[:3, 3] + np.array([dx, dy, 0.0004])
    return T


def _unscrew(world, T, force_n=10.0, max_s=6.0):
    load = SocketLoad(SPEC, world, tcp_pose=lambda: T, down_force_n=lambda: force_n)
    nut = TwinNutRunner(SPEC, load=load, seed=1).connect()
    params = UnscrewParams(max_s=max_s)
    nut.run(Direction.loosen(), duty=1.0)
    t0 = None
    while True:
        nut.advance(params.chunk_s)
        tr = nut.current()
        t0 = float(tr.t_s[0]) if t0 is None else t0
        v = judge_current(tr, t0, params, fault=nut.status().fault)
        if v.done:
            nut.stop()
            return v, load


def test_capture_radius_grows_with_the_extension():
    p = EngagementParams()
    r6 = capture_radius_m(p, EXTENSION_LENGTHS_M["6in"])
    r25 = capture_radius_m(p, EXTENSION_LENGTHS_M["2.5in"])
    assert r6 > 2 * r25
    assert 0.003 < r6 < 0.006 and 0.001 < r25 < 0.0025


@pytest.mark.parametrize(
    "dx, kind",
    [(0.0, ContactKind.SEATED), (0.003, ContactKind.SEATED), (0.006, ContactKind.MISS)],
)
def test_assess_contact_lateral(plan, dx, kind):
    w = _world(plan)
    T = _socket_over(w, PART, dx=dx)
    c = assess_contact(EngagementParams(), T, list(w.ground_truth().parts.values()),
                       SPEC.tool.extension_length_m, cover_on=True)  # fmt: skip
    assert c.kind == kind and c.part_id == PART
    assert c.lateral_m == pytest.approx(dx, abs=1e-6)


def test_short_extension_misses_what_the_long_one_catches(plan):
    w = _world(plan)
    T = _socket_over(w, PART, dx=0.003)
    parts = list(w.ground_truth().parts.values())
    assert assess_contact(EngagementParams(), T, parts, EXTENSION_LENGTHS_M["6in"]).kind == "seated"
    assert assess_contact(EngagementParams(), T, parts, EXTENSION_LENGTHS_M["2.5in"]).kind == "miss"


def test_tilt_reduces_capacity_to_cam_out(plan):
    w = _world(plan)
    parts = list(w.ground_truth().parts.values())
    breakaway = w.ground_truth().parts[PART].breakaway_torque_nm
    caps = []
    for deg in (0.0, 3.0, 5.9):
        c = assess_contact(EngagementParams(), _socket_over(w, PART, tilt=math.radians(deg)), parts,
                           SPEC.tool.extension_length_m)  # fmt: skip
        caps.append(c.capacity_nm)
    assert caps[0] > caps[1] > caps[2]
    assert c.kind == ContactKind.PARTIAL and c.capacity_nm < breakaway


def test_seated_socket_unscrews_and_current_says_removed(plan):
    w = _world(plan)
    v, load = _unscrew(w, _socket_over(w, PART, dx=0.002))
    assert v.signature == Signature.REMOVED
    assert v.profile.breakaway and v.profile.free_spin and v.profile.indicates_removal
    assert w.ground_truth().parts[PART].state == PartState.REMOVED
    assert ("engaged", PART) in load.history


def test_miss_spins_free(plan):
    w = _world(plan)
    v, _ = _unscrew(w, _socket_over(w, PART, dx=0.008))
    assert v.signature == Signature.NO_ENGAGEMENT
    assert v.profile.peak_a < UnscrewParams().load_a
    assert w.ground_truth().parts[PART].state == PartState.FASTENED


def test_seized_fastener_stalls(plan):
    w = _world(plan, **{PART: PartState.SEIZED})
    v, _ = _unscrew(w, _socket_over(w, PART))
    assert v.signature == Signature.STALL
    assert w.ground_truth().parts[PART].state == PartState.SEIZED


def test_tilted_socket_cams_out_and_leaves_the_fastener(plan):
    w = _world(plan)
    prm = EngagementParams()
    # lean so that the socket transmits 60 % of the break-away torque
    frac = 0.6 * w.ground_truth().parts[PART].breakaway_torque_nm / prm.camout_full_nm
    lean = prm.tilt_max_rad - frac * (prm.tilt_max_rad - prm.tilt_full_rad)
    dx = 0.002
    v, load = _unscrew(
        w, _socket_over(w, PART, dx=dx, tilt=lean - dx / SPEC.tool.extension_length_m)
    )
    # the slip at the first impact is too short for the current sensor to see: the profile shows
    # no removal (a cam-out or no engagement), never a removal
    assert v.signature in (Signature.CAM_OUT, Signature.NO_ENGAGEMENT)
    assert not v.profile.indicates_removal
    assert ("slipped", PART) in load.history
    assert w.ground_truth().parts[PART].present


def test_without_down_force_the_socket_rides_off(plan):
    w = _world(plan)
    _v, load = _unscrew(w, _socket_over(w, PART), force_n=0.0)
    assert w.ground_truth().parts[PART].present
    assert ("free", PART) in load.history
