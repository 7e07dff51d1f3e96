"""Plans from pack descriptions: `plan_from_pack`, the generic generator and the named layouts.

    pack = generic_pack(seed=3)                  # a plausible pack from a few numbers, seeded
    plan = plan_from_pack(pack)                  # its plan: steps, fasteners with poses
    plan = layout("compact_stepped")             # a named synthetic layout (data/packs/*.toml)

A description's fastener groups become the posed parts of the steps they name (pose at the cover's
surface there, `PackDescription.surface_z`, identity orientation: z up), its steps' `parts` counts
become parts without a pose (to be registered by a scan), and the step that `removes_cover` gets
the top cover itself. Part ids: `<step>.<type><nn>` numbered per step and type. See docs/packs.md.
"""

from __future__ import annotations

from collections import defaultdict
from importlib import resources
from typing import Any

import numpy as np

from rapid.errors import PlanError
from rapid.geometry import Pose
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
from rapid.plan.pack import PackDescription

__all__ = [
    "plan_from_pack",
    "generic_pack",
    "generic_plan",
    "GENERIC_DEFAULTS",
    "LAYOUTS",
    "layout_pack",
    "layout",
    "DEFAULT_MIX",
]

DEFAULT_MIX = {"screw": 0.5, "nut": 0.3, "bolt": 0.2}
"""The generic pack's fastener mix (shares of the cover's fasteners by kind)."""

LAYOUTS = ("compact_stepped", "long_recessed")
"""The named synthetic layouts shipped in `rapid/plan/data/packs/<name>.toml`."""

_TYPES = {
    # kind: (thread, drive, torque [N m]) of the generic pack's fastener types
    "screw": ("M6", "hex_socket", 10.0),
    "nut": ("M8", "hex", 25.0),
    "bolt": ("M8", "hex", 25.0),
}


def _fastener(t) -> Fastener:
    return Fastener(
        thread=ThreadSize(t.thread) if t.thread else None,
        drive=Drive(t.drive) if t.drive else None,
        torque_nm=t.torque_nm,
        socket_size_m=t.socket_size_m,
        thread_length_m=t.thread_length_m,
    )


def plan_from_pack(
    pack: PackDescription, *, plan_id: str | None = None, name: str | None = None
) -> Plan:
    """The plan of `pack` (see the module docstring); `PlanError` for a description without
    steps."""
    if not pack.steps:
        raise PlanError(
            f"pack '{pack.id}' has no steps: a plan needs at least one", path="pack.steps"
        )
    by_step: dict[str, list[Part]] = defaultdict(list)
    numbers: dict[tuple[str, str], int] = defaultdict(int)
    for g, k, type_name, x, y in pack.fastener_positions():
        group = pack.fasteners[g]
        t = pack.fastener_type(type_name)
        numbers[(group.step, t.name)] += 1
        z = pack.surface_z(x, y)
        by_step[group.step].append(
            Part(
                id=f"{group.step}.{t.name}{numbers[(group.step, t.name)]:02d}",
                label=t.text,
                kind=PartKind(t.kind),
                pose=Pose.from_xyz(_um(x), _um(y), _um(z)),
                fastener=_fastener(t),
                source=PartSource.TEMPLATE,
                confidence=0.5,
                notes=f"pack description: fasteners[{g}] ({group.pattern}), fastener {k}",
            )
        )
    steps = []
    for i, s in enumerate(pack.steps):
        parts = list(by_step.get(s.id, []))
        if s.removes_cover:
            parts.append(
                Part(
                    id=f"{s.id}.top_cover",
                    label="top cover",
                    kind=PartKind.COVER,
                    pose=Pose.from_xyz(0.0, 0.0, _um(pack.top_z_m)),
                    source=PartSource.TEMPLATE,
                    confidence=0.5,
                    notes="nominal: centre of the cover at the main panel's height",
                )
            )
        for c in s.parts:
            slug = c.label.replace(" ", "_")
            t = pack.fastener_type(c.fastener_type) if c.fastener_type else None
            for n in range(c.count):
                parts.append(
                    Part(
                        id=f"{s.id}.{slug}{n + 1:02d}",
                        label=c.label,
                        kind=PartKind(c.kind),
                        fastener=_fastener(t) if t is not None and c.kind in _TYPES else None,
                        source=PartSource.TEMPLATE,
                        confidence=0.0,
                        notes="to be registered by a scan",
                    )
                )
        steps.append(
            Step(
                id=s.id,
                name=s.name,
                description=s.description,
                actor=Actor(s.actor),
                hazards=[Hazard(h) for h in s.hazards],
                tool=s.tool,
                requires=[pack.steps[i - 1].id] if i else [],
                expected_count=len(parts),
                manual_time_s=s.manual_time_s,
                manual_workers=s.manual_workers,
                parts=parts,
            )
        )
    kind = "synthetic layout" if pack.synthetic else "pack"
    return Plan(
        id=plan_id or pack.id.replace("_", "-"),
        name=name or pack.name,
        battery_model=pack.id,
        description=f"From the {kind} description '{pack.id}'"
        + (f" (modelled on {pack.modelled_on})" if pack.modelled_on else "")
        + ". Poses in the battery frame, nominal: a scan registers them on the pack.",
        pack=pack,
        steps=steps,
    )


def _um(v: float) -> float:
    return round(float(v), 6)


# ---- the generic generator ---------------------------------------------------------------------
GENERIC_DEFAULTS: dict[str, tuple[float, float]] = {
    "length_m": (1.5, 2.3),
    "width_m": (1.1, 1.45),
    "flange_z_m": (0.12, 0.2),
    "rim_pitch_m": (0.075, 0.12),
}
"""Ranges the generic generator draws a number from when it is not given."""


def _mix_cycle(mix: dict[str, float], rng: np.random.Generator, n: int = 10) -> list[str]:
    """A cycle of `n` kinds approximating the shares of `mix` (largest remainder), shuffled."""
    total = sum(mix.values())
    want = {k: n * v / total for k, v in mix.items() if v > 0}
    counts = {k: int(v) for k, v in want.items()}
    for k in sorted(want, key=lambda k: counts[k] - want[k])[: n - sum(counts.values())]:
        counts[k] += 1
    cycle = [k for k, c in counts.items() for _ in range(c)]
    rng.shuffle(cycle)
    return cycle


def generic_pack(
    seed: int = 0,
    *,
    length_m: float | None = None,
    width_m: float | None = None,
    flange_z_m: float | None = None,
    rim_pitch_m: float | None = None,
    rim_count: int | None = None,
    rim_inset_m: float = 0.025,
    inner_rows: int | None = None,
    inner_columns: int | None = None,
    mix: dict[str, float] | None = None,
    panel_heights_m: list[float] | None = None,
    recess: bool | None = None,
) -> PackDescription:
    """A plausible pack from a few numbers; what is not given is drawn from `seed`.

    Size `length_m` x `width_m`; the rim flange at `flange_z_m` above the table, `rim_inset_m` in
    from the outline, fasteners every `rim_pitch_m` (or `rim_count` in all); the main panel 4-15 mm
    above the flange; `inner_rows` x `inner_columns` fasteners on the panel (cross-member rows);
    `mix` the shares of screws, nuts and bolts; a raised panel per `panel_heights_m` entry (its
    height above the main panel), in bands across the pack; optionally a recessed channel along
    the middle. Screws M6 hex socket 10 N m, nuts M8 25 N m, M8 hex flange bolts 25 N m.
    """
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 15])

    def draw(name: str, given):
        lo, hi = GENERIC_DEFAULTS[name]
        return float(given) if given is not None else round(float(rng.uniform(lo, hi)), 3)

    L, W = draw("length_m", length_m), draw("width_m", width_m)
    flange = draw("flange_z_m", flange_z_m)
    pitch = None if rim_count is not None else draw("rim_pitch_m", rim_pitch_m)
    rows = int(rng.integers(0, 3)) if inner_rows is None else int(inner_rows)
    cols = int(rng.integers(3, 7)) if inner_columns is None else int(inner_columns)
    if panel_heights_m is None:
        panel_heights_m = [
            round(float(rng.uniform(0.01, 0.04)), 3) for _ in range(rng.integers(0, 3))
        ]
    recess = bool(rng.random() < 0.4) if recess is None else recess
    mix = dict(DEFAULT_MIX if mix is None else mix)
    unknown = sorted(set(mix) - set(_TYPES))
    if unknown or not any(v > 0 for v in mix.values()) or any(v < 0 for v in mix.values()):
        raise PlanError(f"mix: shares of {sorted(_TYPES)} (>= 0, one > 0), got {mix}", path="mix")
    drop = round(float(rng.uniform(0.004, 0.015)), 4)
    top = flange + drop
    fw = max(0.05, rim_inset_m + 0.025)
    hx, hy = 0.5 * L, 0.5 * W
    # raised panels: bands across the pack, separated along x
    panels: list[dict[str, Any]] = []
    n = len(panel_heights_m)
    if n:
        span = 2 * (hx - fw - 0.05)
        width = span / n
        for i, h in enumerate(panel_heights_m):
            x0 = -hx + fw + 0.05 + i * width + 0.04
            x1 = x0 + width - 0.08
            y = hy - fw - float(rng.uniform(0.06, 0.15))
            panels.append(
                dict(
                    name=f"raised panel {i + 1}",
                    kind="raised",
                    region=dict(
                        x_min=round(x0, 3),
                        x_max=round(x1, 3),
                        y_min=round(-y, 3),
                        y_max=round(y, 3),
                    ),
                    top_z_m=round(top + h, 4),
                )
            )
    if recess:
        panels.append(
            dict(
                name="service channel",
                kind="recess",
                region=dict(
                    x_min=round(-0.3 * L, 3), x_max=round(0.3 * L, 3), y_min=-0.06, y_max=0.06
                ),
                top_z_m=round(top - float(rng.uniform(0.008, 0.02)), 4),
            )
        )
    height = max([top] + [p["top_z_m"] for p in panels])
    cycle = _mix_cycle(mix, rng)
    kinds = sorted(set(cycle))
    types = [
        dict(name=k, kind=k, thread=_TYPES[k][0], drive=_TYPES[k][1], torque_nm=_TYPES[k][2])
        for k in kinds
    ]
    groups: list[dict[str, Any]] = [
        dict(
            pattern="rim",
            step="s01",
            types=cycle,
            inset_m=rim_inset_m,
            corner_m=0.04,
            **({"count": int(rim_count)} if rim_count is not None else {"pitch_m": pitch}),
        )
    ]
    if rows and cols:
        # cross-member rows on the panel, kept 3 cm off every panel's edge
        ys = np.linspace(-0.6 * (hy - fw), 0.6 * (hy - fw), rows) if rows > 1 else [0.0]
        xs = np.linspace(-(hx - fw - 0.12), hx - fw - 0.12, cols)
        pts = []
        for y in ys:
            for x in xs:
                if any(_near_edge(p["region"], x, y, 0.03) for p in panels):
                    continue
                pts.append((round(float(x), 4), round(float(y), 4)))
        if pts:
            inner = kinds[int(rng.integers(len(kinds)))]
            groups.append(dict(pattern="points", step="s01", type=inner, points=pts))
    nx = max(4, round((L - 2 * fw) / 0.13))
    ny = 2 if W < 1.3 else 3
    modules = nx * ny
    data = dict(
        id=f"generic_{int(seed)}",
        name=f"generic pack (seed {int(seed)})",
        synthetic=True,
        modelled_on="no particular pack: a plausible layout drawn from a few numbers "
        "(rapid plan new --template generic)",
        outline=dict(length_m=L, width_m=W, height_m=round(height, 4)),
        cover=dict(
            top_z_m=round(top, 4),
            flange_z_m=flange,
            flange_width_m=round(fw, 4),
            panels=panels,
            material=_generic_material(rng),
        ),
        fastener_types=types,
        fasteners=groups,
        steps=[
            dict(
                id="s01",
                name="cover fasteners",
                actor="robot",
                tool="nut-runner",
                description="Remove the screws, nuts and bolts holding the top cover",
            ),
            dict(
                id="s02",
                name="cover plate",
                actor="human",
                hazards=["high_voltage", "sharp_edges"],
                removes_cover=True,
                description="Lift the top cover off",
            ),
            dict(
                id="s03",
                name="busbars",
                actor="both",
                hazards=["high_voltage"],
                description="Remove the pack-level busbars",
                parts=[dict(label="busbar", kind="busbar", count=int(rng.integers(2, 9)))],
            ),
            dict(
                id="s04",
                name="module screws",
                actor="robot",
                tool="nut-runner",
                description="Take out the screws holding the modules",
                parts=[dict(label="module screw", kind="screw", count=2 * modules)],
            ),
            dict(
                id="s05",
                name="battery modules",
                actor="human",
                hazards=["heavy_lift", "pinch_point"],
                description="Lift the modules out",
                parts=[dict(label="battery module", kind="module", count=modules)],
            ),
        ],
        interior=dict(module_grid=[nx, ny], depth_m=0.05),
    )
    from rapid.plan.io import pack_from_dict

    return pack_from_dict(data, source=f"generic pack (seed {seed})")


def _near_edge(region: dict, x: float, y: float, pad: float) -> bool:
    """Within `pad` of the region's boundary, inside or out."""
    inside_outer = (
        region["x_min"] - pad <= x <= region["x_max"] + pad
        and region["y_min"] - pad <= y <= region["y_max"] + pad
    )
    inside_inner = (
        region["x_min"] + pad < x < region["x_max"] - pad
        and region["y_min"] + pad < y < region["y_max"] - pad
    )
    return inside_outer and not inside_inner


def _generic_material(rng: np.random.Generator) -> dict:
    """One of the cover materials packs use, its colour jittered."""
    choices = [
        ("painted steel", "painted", (0.05, 0.055, 0.06)),
        ("painted steel", "painted", (0.16, 0.17, 0.19)),
        ("zinc-coated steel", "steel", (0.52, 0.53, 0.55)),
        ("aluminium", "aluminium", (0.68, 0.69, 0.71)),
        ("sheet moulding compound", "composite", (0.09, 0.09, 0.1)),
    ]
    material, finish, rgb = choices[int(rng.integers(len(choices)))]
    k = float(rng.uniform(0.9, 1.1))
    rgba = [round(min(1.0, c * k), 3) for c in rgb] + [1.0]
    return dict(material=material, finish=finish, rgba=rgba, beads=bool(rng.random() < 0.6))


def generic_plan(seed: int = 0, **params) -> Plan:
    """`plan_from_pack(generic_pack(seed, **params))`."""
    return plan_from_pack(generic_pack(seed, **params))


# ---- named layouts ------------------------------------------------------------------------------
def layout_pack(name: str) -> PackDescription:
    """The named layout's description (`LAYOUTS`)."""
    if name not in LAYOUTS:
        raise PlanError(f"unknown layout {name!r}; layouts are {list(LAYOUTS)}")
    from rapid.plan.io import loads_pack

    text = resources.files("rapid.plan").joinpath("data", "packs", f"{name}.toml").read_text()
    return loads_pack(text, source=f"layout {name}", toml=True)


def layout(name: str) -> Plan:
    """The named layout's plan."""
    return plan_from_pack(layout_pack(name))
