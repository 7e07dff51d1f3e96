"""The Ioniq 5 template: Table I, and the cover derived from the research cell's scan."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rapid.cell.spec import BatterySpec, CellSpec
from rapid.plan import Actor, Hazard, PartKind, PartSource, PartState
from rapid.plan.arpa import (
    fit_transform,
    read_research_scan,
    research_cell_transform,
)
from rapid.plan.templates import TEMPLATES, ioniq5, template
from rapid.plan.templates.hyundai_ioniq5 import cover_fasteners

# SHA-256 of the research system's published parts list (correlllab/arpa_ws,
# hyundai_ioniq_parts_list.json), of which the package holds a copy.
RESEARCH_SCAN_SHA256 = "710b63e45b24f3cfce05900fdc25160896dbf8ec14a2c0a435c817c73214fcd6"

# Table I of the paper: (description, time s, workers, count or None)
TABLE_I = [
    ("Remove 8 large screws on top cover", 120, 2, 8),
    ("Remove 70 screws and nuts holding top cover", 501, 2, 70),
    ("Remove cover plate", 27, 2, 1),
    ("Remove two busbars to break battery voltage into two", 100, 2, 2),
    ("Remove two large cables connecting across battery", 173, 2, 2),
    ("Remove 6+1 large busbars", 190, 2, 7),
    ("Remove 3 busbars from battery controller", 136, 2, 3),
    ("Remove 8 wire harnesses", 420, 2, 8),
    ("Take out 24 small bus bars (battery module interconnects)", 456, 2, 24),
    ("Take out first layer of screws holding in battery modules (80 screws)", 960, 2, 80),
    ("Take out second layer of M14 screws", 307, 2, None),
    ("Remove 32 battery modules", 343, 3, 32),
]


@pytest.fixture(scope="module")
def plan():
    return ioniq5()


def test_twelve_steps_of_table_one(plan) -> None:
    assert len(plan.steps) == 12
    for step, (desc, t, workers, count) in zip(plan.steps, TABLE_I, strict=True):
        assert step.description == desc
        assert step.manual_time_s == t and step.manual_workers == workers
        assert step.expected_count == count
        assert step.tool is None or step.tool
    assert sum(s.manual_time_s for s in plan.steps) == 3733
    # strictly ordered: each step requires the one before it
    assert [s.requires for s in plan.steps[1:]] == [[p.id] for p in plan.steps[:-1]]


def test_cover_steps_hold_8_and_68_fasteners(plan) -> None:
    s1, s2 = plan.steps[0], plan.steps[1]
    assert len(s1.parts) == 8 and all(p.kind == PartKind.SCREW for p in s1.parts)
    kinds = [p.kind for p in s2.parts]
    assert len(s2.parts) == 68
    assert kinds.count(PartKind.SCREW) == 41 and kinds.count(PartKind.NUT) == 27
    assert all(p.pose is not None and p.source == PartSource.VISION for p in s2.parts)
    assert sum(p.pose is not None for p in s1.parts) == 7  # the 8th waits for a scan
    assert all(p.state == PartState.PENDING for _, p in plan.iter_parts())
    assert s1.actor == s2.actor == Actor.ROBOT and not s1.hazards and not s2.hazards


def test_later_steps_are_to_be_registered(plan) -> None:
    for step in plan.steps[3:]:
        assert all(p.pose is None and p.source == PartSource.TEMPLATE for p in step.parts)
        assert len(step.parts) == (step.expected_count or 0)
        assert all("registered by a scan" in p.notes for p in step.parts)
    assert Hazard.HIGH_VOLTAGE in plan.step("s04").hazards
    assert plan.step("s04").needs_confirmation
    assert Hazard.HEAVY_LIFT in plan.step("s12").hazards


def test_cover_poses_lie_on_the_pack_in_the_battery_frame(plan) -> None:
    spec = CellSpec.default()
    lx, ly, h = spec.battery.size_m
    P = np.array([p.pose.position.array() for p in plan.step("s02").parts])
    # inside the footprint (the flange runs along the edge: within 2 cm of the outline)
    assert np.all(np.abs(P[:, 0]) <= lx / 2 + 0.02) and np.all(np.abs(P[:, 1]) <= ly / 2 + 0.02)
    # on the flange at the pack's height, within the scan's depth noise
    assert np.all(np.abs(P[:, 2] - h) < 0.015)
    assert abs(np.median(P[:, 2]) - h) < 0.002
    # centred: the footprint of the fasteners is symmetric about the origin
    assert np.allclose((P[:, :2].min(0) + P[:, :2].max(0)) / 2, 0.0, atol=0.03)
    # no duplicates left: distinct fasteners at least 4 cm apart
    d = np.linalg.norm(P[:, None, :2] - P[None, :, :2], axis=-1) + np.eye(len(P))
    assert d.min() > 0.04
    # world poses through the spec: the cover is above the table
    T = spec.T_world_battery()
    z_world = (T @ np.c_[P, np.ones(len(P))].T)[2]
    assert np.all(z_world > spec.battery.table_height_m)


def test_every_scan_detection_is_accounted_for(plan) -> None:
    cover = cover_fasteners(CellSpec.default().battery.size_m[2])
    used = [
        m for group in (cover.fasteners, cover.ambiguous, cover.large_screw_holes) for m in group
    ]
    members = [k for m in used for k in m.members]
    assert len(members) == len(set(members))
    scan = {e.key for e in read_research_scan()}
    assert len(scan) == 100
    fastener_keys = {k for k in scan if not k.startswith("Screw Hole")}
    assert fastener_keys <= set(members)  # every nut, screw and the bolt is in some part
    # the 70 of Table I = the 68 parts + the 2 positions the scan also saw as an empty hole
    assert len(cover.fasteners) == 68 and len(cover.ambiguous) == 2
    assert sorted(m.label for m in cover.ambiguous) == ["bolt", "screw"]
    note = plan.step("s02").notes
    assert "Bolt_0" in note and "Screw_23" in note


def test_ghost_only_fasteners_are_flagged(plan) -> None:
    low = [p for p in plan.step("s02").parts if p.confidence < 0.9]
    assert low and all("depth error" in p.notes for p in low)


def test_packaged_scan_is_the_reference_file() -> None:
    import hashlib
    from importlib import resources

    raw = resources.files("rapid.plan").joinpath("data/arpa_ws_hyundai_ioniq_parts_list.json")
    assert hashlib.sha256(raw.read_bytes()).hexdigest() == RESEARCH_SCAN_SHA256
    data = json.loads(raw.read_text())
    assert {e.key: list(e.p) for e in read_research_scan()} == data


def test_fit_recovers_a_known_placement() -> None:
    """Move the scan by a known yaw and offset: the fitted battery coordinates do not change."""
    P = np.array([e.p for e in read_research_scan()])
    T0 = fit_transform(P, 0.16)
    rng = np.random.default_rng(7)
    for _ in range(5):
        yaw = rng.uniform(-0.3, 0.3)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        t = rng.uniform(-2, 2, 3)
        Q = P @ R.T + t
        T1 = fit_transform(Q, 0.16)
        a = P @ T0[:3, :3].T + T0[:3, 3]
        b = Q @ T1[:3, :3].T + T1[:3, 3]
        assert np.allclose(a, b, atol=1e-9)
    # the fitted frame is a proper rigid transform with z kept vertical
    assert np.allclose(T0[:3, :3] @ T0[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.allclose(T0[2, :3], [0, 0, 1])
    # the pack's long axis in that robot's frame: R_arpa_battery = R_battery_arpa^T
    yaw_deg = math.degrees(math.atan2(T0[0, 1], T0[0, 0]))
    assert -3 < yaw_deg < 0  # the research pack sat ~1.4 deg off that robot's x axis


def test_pack_height_comes_from_the_spec() -> None:
    spec = CellSpec(battery=BatterySpec(size_m=(2.12, 1.22, 0.30)))
    p = ioniq5(spec)
    z = np.median([x.pose.position.z for x in p.step("s02").parts])
    assert abs(z - 0.30) < 0.002
    assert np.allclose(
        research_cell_transform(0.30)[2, 3] - research_cell_transform(0.16)[2, 3], 0.14
    )
    assert p.step("s03").parts[0].pose.position.z == pytest.approx(0.30)


def test_template_registry() -> None:
    assert set(TEMPLATES) == {"ioniq5", "generic", "compact_stepped", "long_recessed"}
    assert template("ioniq5") == ioniq5()
    with pytest.raises(Exception, match="unknown template 'leaf'"):
        template("leaf")
