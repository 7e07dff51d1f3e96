"""The Hyundai Ioniq 5 pack: the 12 steps of the research team's manual teardown (paper, Table I).

Steps 1 and 2 (the top cover) are populated from the research cell's own scan of the pack
(`rapid/plan/data/arpa_ws_hyundai_ioniq_parts_list.json`, 100 detections in that robot's frame),
expressed in our `battery` frame by `rapid.plan.arpa.research_cell_transform` and deduplicated by
`rapid.plan.scan_dedup.deduplicate`:

- step 2, the fasteners holding the cover: the merged screw and nut detections give 42 screws and
  27 nuts, plus the one bolt: the 70 of Table I. Two of these 70 positions the scan also saw as an
  empty "screw hole" (within 15 mm): the bolt and one screw. They are ambiguous and left out, which
  leaves the 68 fasteners of the experiments, 41 screws and 27 nuts;
- step 1, the 8 large screws: the 7 "screw hole" detections that coincide with no fastener are
  where the large screws sit (the scan was taken with them out); the 8th was not seen and waits,
  without a pose, to be registered by a scan.

Steps 3-12 carry their counts from Table I as parts without a pose, to be registered by a scan
(step 11 has no count in the table and starts empty). Details: docs/plan.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.geometry import Pose
from rapid.plan.arpa import read_research_scan, research_cell_transform
from rapid.plan.models import (
    Actor,
    Drive,
    Fastener,
    Hazard,
    Part,
    PartKind,
    PartSource,
    Plan,
    Step,
    ThreadSize,
)
from rapid.plan.pack import CoverProfile, FastenerType, Interior, Outline, PackDescription, PackStep
from rapid.plan.scan_dedup import Detection, MergedPart, deduplicate

__all__ = ["ioniq5", "ioniq5_pack", "cover_fasteners", "HOLE_COINCIDENCE_M"]

HOLE_COINCIDENCE_M = 0.015
"""A fastener and a screw-hole detection closer than this (horizontally) are the same spot [m]."""

_REGISTER = "to be registered by a scan"


@dataclass(frozen=True)
class CoverFasteners:
    """The top cover as the research scan shows it, in the `battery` frame."""

    fasteners: list[MergedPart]  # step 2: the 68 screws and nuts
    ambiguous: list[MergedPart]  # fastener positions also seen as an empty hole (left out)
    large_screw_holes: list[MergedPart]  # step 1: holes of the large screws


def cover_fasteners(pack_height_m: float) -> CoverFasteners:
    """Deduplicate the research scan and sort it into the cover's steps (see the module docstring)."""
    T = research_cell_transform(pack_height_m)
    dets = []
    for e in read_research_scan():
        p = T[:3, :3] @ np.asarray(e.p) + T[:3, 3]
        dets.append(Detection(e.key, e.label, (_mm6(p[0]), _mm6(p[1]), _mm6(p[2]))))
    merged = deduplicate(dets)
    holes = [m for m in merged if m.label == "screw hole"]
    fasteners = [m for m in merged if m.label != "screw hole"]

    def near(a: MergedPart, b: MergedPart) -> bool:
        return math.dist(a.p[:2], b.p[:2]) < HOLE_COINCIDENCE_M

    ambiguous = [f for f in fasteners if any(near(f, h) for h in holes)]
    clear = [f for f in fasteners if f not in ambiguous]
    free_holes = [h for h in holes if not any(near(h, f) for f in fasteners)]
    return CoverFasteners(clear, ambiguous, free_holes)


def _mm6(v: float) -> float:
    """Round to a micrometre: the scan is good to millimetres, JSON stays readable."""
    return round(float(v), 6)


def _fastener_part(pid: str, m: MergedPart, label: str, kind: PartKind) -> Part:
    note = f"research scan: {', '.join(m.members)}"
    if m.ghost_only:
        note += "; every detection had a depth error, z set to the flange height"
    return Part(
        id=pid,
        label=label,
        kind=kind,
        pose=Pose.from_xyz(*(_mm6(v) for v in m.p)),
        fastener=Fastener(drive=Drive.HEX),
        source=PartSource.VISION,
        confidence=0.5 if m.ghost_only else 0.9,
        notes=note,
    )


def _placeholders(step_id: str, n: int, label: str, kind: PartKind, **kw) -> list[Part]:
    slug = label.replace(" ", "_")
    return [
        Part(
            id=f"{step_id}.{slug}{i + 1:02d}",
            label=label,
            kind=kind,
            source=PartSource.TEMPLATE,
            confidence=0.0,
            notes=_REGISTER,
            **kw,
        )
        for i in range(n)
    ]


def ioniq5_pack(spec: CellSpec | None = None) -> PackDescription:
    """The Ioniq 5's pack description, for the cell `spec`'s battery (outline, mass, voltage).

    Its cover fasteners are the research scan's (in the plan's parts), so the description holds
    their types but no fastener groups; the flange's height and width are left to be taken from
    those fasteners (`null`), the main panel's top is the outline's height, and the cover is the
    dark glossy painted steel of the research cell's pack with its beads and warning label. The
    twin builds exactly the cover it built before descriptions existed from it."""
    spec = spec or CellSpec.default()
    b = spec.battery
    L, W, H = (float(v) for v in b.size_m)
    return PackDescription(
        id=b.model,
        name="Hyundai Ioniq 5 pack",
        synthetic=False,
        description=(
            "The research cell's pack (RAPID paper): outline 2.12 m x 1.22 m, 800 V; the top "
            "cover's 8 large screws, 41 screws and 27 nuts from the research cell's scan."
        ),
        outline=Outline(length_m=L, width_m=W, height_m=H),
        mass_kg=b.mass_kg,
        voltage_v=b.voltage_v,
        cover=CoverProfile(),
        fastener_types=[
            FastenerType(name="large_screw", kind="screw", label="large screw", drive="hex"),
            FastenerType(name="screw", kind="screw", drive="hex"),
            FastenerType(name="nut", kind="nut", drive="hex"),
            FastenerType(name="bolt", kind="bolt", drive="hex"),
            FastenerType(name="module_screw", kind="screw", label="module screw", drive="hex"),
            FastenerType(name="m14_screw", kind="screw", drive="hex", thread="M14"),
        ],
        steps=[
            PackStep(
                id="s03",
                name="cover plate",
                actor="human",
                hazards=["high_voltage", "sharp_edges"],
                removes_cover=True,
            ),
        ],  # fmt: skip
        interior=Interior(module_grid=(16, 2), depth_m=0.06),
    )


def ioniq5(spec: CellSpec | None = None) -> Plan:
    """The Ioniq 5 plan for the cell `spec` (default: the research cell).

    The cover flange lies at the pack's height, `spec.battery.size_m[2]`, in the battery frame.
    """
    spec = spec or CellSpec.default()
    pack_height_m = float(spec.battery.size_m[2])
    cover = cover_fasteners(pack_height_m)

    large = [
        Part(
            id=f"s01.large_screw{i + 1:02d}",
            label="large screw",
            kind=PartKind.SCREW,
            pose=Pose.from_xyz(*(_mm6(v) for v in h.p)),
            fastener=Fastener(drive=Drive.HEX),
            source=PartSource.VISION,
            confidence=0.8,
            notes=f"at the screw hole of the research scan: {', '.join(h.members)}",
        )
        for i, h in enumerate(cover.large_screw_holes)
    ]
    for i in range(len(large), 8):
        large.append(
            Part(
                id=f"s01.large_screw{i + 1:02d}",
                label="large screw",
                kind=PartKind.SCREW,
                fastener=Fastener(drive=Drive.HEX),
                source=PartSource.TEMPLATE,
                confidence=0.0,
                notes=f"not seen in the research scan; {_REGISTER}",
            )
        )

    screws = [m for m in cover.fasteners if m.label == "screw"]
    nuts = [m for m in cover.fasteners if m.label == "nut"]
    others = [m for m in cover.fasteners if m.label not in ("screw", "nut")]
    cover_parts = [
        _fastener_part(f"s02.screw{i + 1:02d}", m, "screw", PartKind.SCREW)
        for i, m in enumerate(screws)
    ] + [_fastener_part(f"s02.nut{i + 1:02d}", m, "nut", PartKind.NUT) for i, m in enumerate(nuts)]
    cover_parts += [
        _fastener_part(f"s02.{m.label.replace(' ', '_')}{i + 1:02d}", m, m.label, PartKind.BOLT)
        for i, m in enumerate(others)
    ]
    left_out = "; ".join(
        f"{m.label} at ({m.p[0]:.3f}, {m.p[1]:.3f}, {m.p[2]:.3f}) m [{', '.join(m.members)}]"
        for m in cover.ambiguous
    )

    hv, sharp, heavy, pinch = (
        Hazard.HIGH_VOLTAGE,
        Hazard.SHARP_EDGES,
        Hazard.HEAVY_LIFT,
        Hazard.PINCH_POINT,
    )
    nr = "nut-runner (high torque)"
    rows: list[tuple] = [
        # id, name, description, actor, hazards, tool, count, time_s, workers, parts, notes
        ("s01", "large cover screws", "Remove 8 large screws on top cover", Actor.ROBOT, [],
         "large nut-runner", 8, 120, 2, large, ""),
        ("s02", "cover fasteners", "Remove 70 screws and nuts holding top cover", Actor.ROBOT, [],
         nr, 70, 501, 2, cover_parts,
         "68 of the 70 (41 screws, 27 nuts), as in the experiments; left out because the scan "
         f"also saw an empty screw hole there: {left_out}"),
        ("s03", "cover plate", "Remove cover plate", Actor.HUMAN, [hv, sharp], None, 1, 27, 2,
         [Part(id="s03.top_cover", label="top cover", kind=PartKind.COVER,
               pose=Pose.from_xyz(0.0, 0.0, pack_height_m), source=PartSource.TEMPLATE,
               confidence=0.5, notes="nominal: centre of the cover at the pack's height")],
         "exposes the high-voltage busbars"),
        ("s04", "split busbars", "Remove two busbars to break battery voltage into two",
         Actor.BOTH, [hv], nr, 2, 100, 2, _placeholders("s04", 2, "busbar", PartKind.BUSBAR), ""),
        ("s05", "cross cables", "Remove two large cables connecting across battery", Actor.BOTH,
         [hv], nr, 2, 173, 2, _placeholders("s05", 2, "cable", PartKind.CABLE), ""),
        ("s06", "large busbars", "Remove 6+1 large busbars", Actor.BOTH, [hv], nr, 7, 190, 2,
         _placeholders("s06", 7, "large busbar", PartKind.BUSBAR), ""),
        ("s07", "controller busbars", "Remove 3 busbars from battery controller", Actor.BOTH, [hv],
         nr, 3, 136, 2, _placeholders("s07", 3, "controller busbar", PartKind.BUSBAR), ""),
        ("s08", "wire harnesses", "Remove 8 wire harnesses", Actor.HUMAN, [hv],
         "small screwdriver, flathead", 8, 420, 2,
         _placeholders("s08", 8, "wire harness", PartKind.WIRE_HARNESS), ""),
        ("s09", "module interconnects",
         "Take out 24 small bus bars (battery module interconnects)", Actor.BOTH, [hv],
         "nut-runner, small screwdriver", 24, 456, 2,
         _placeholders("s09", 24, "small busbar", PartKind.BUSBAR), ""),
        ("s10", "module screws, layer 1",
         "Take out first layer of screws holding in battery modules (80 screws)", Actor.ROBOT, [],
         nr, 80, 960, 2,
         _placeholders("s10", 80, "module screw", PartKind.SCREW, fastener=Fastener(drive=Drive.HEX)),
         ""),
        ("s11", "module screws, layer 2", "Take out second layer of M14 screws",
         Actor.ROBOT, [], "nut-runner (high torque) M14", None, 307, 2, [],
         "Table I gives no count: the M14 screws are all to be registered by a scan "
         f"(thread {ThreadSize.M14.value})"),
        ("s12", "battery modules", "Remove 32 battery modules", Actor.HUMAN, [heavy, pinch],
         "crowbar", 32, 343, 3, _placeholders("s12", 32, "battery module", PartKind.MODULE), ""),
    ]  # fmt: skip
    steps = []
    for k, (sid, name, desc, actor, hazards, tool, count, t, workers, parts, notes) in enumerate(
        rows
    ):
        steps.append(
            Step(
                id=sid,
                name=name,
                description=desc,
                actor=actor,
                hazards=hazards,
                tool=tool,
                requires=[rows[k - 1][0]] if k else [],
                expected_count=count,
                manual_time_s=float(t),
                manual_workers=workers,
                parts=parts,
                notes=notes,
            )
        )
    return Plan(
        id="ioniq5",
        name="Hyundai Ioniq 5 pack",
        battery_model=spec.battery.model,
        pack=ioniq5_pack(spec),
        description=(
            "The 12 steps of the manual teardown (RAPID paper, Table I). Poses in the battery "
            "frame; the top cover's fasteners from the research cell's scan, deduplicated."
        ),
        steps=steps,
    )
