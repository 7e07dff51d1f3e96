"""The pack description's rules across fields (`pack_problems`), reported with their paths."""

from __future__ import annotations

import math

from rapid.plan.pack import (
    MIN_FASTENER_SPACING_M,
    GridPattern,
    PackDescription,
    PanelKind,
    PointsPattern,
    RimPattern,
    _positions,
)

__all__ = ["pack_problems"]


def pack_problems(pack: PackDescription) -> list[tuple[str, str]]:
    """Rules across fields, as (JSON path, message) pairs; empty when the description is
    consistent."""
    problems: list[tuple[str, str]] = []
    hx, hy, H = 0.5 * pack.outline.length_m, 0.5 * pack.outline.width_m, pack.outline.height_m
    c = pack.cover
    for name in ("top_z_m", "flange_z_m"):
        v = getattr(c, name)
        if v is not None and v > H + 1e-9:
            problems.append((f"cover.{name}", f"{v} m is above the outline's height {H} m"))
    if c.flange_width_m is not None and c.flange_width_m >= min(hx, hy):
        problems.append(
            ("cover.flange_width_m", f"{c.flange_width_m} m leaves no panel inside the flange")
        )
    for i, panel in enumerate(c.panels):
        if not panel.region.within(hx, hy):
            problems.append(
                (
                    f"cover.panels[{i}].region",
                    f"reaches outside the outline (|x| <= {hx} m, |y| <= {hy} m)",
                )
            )
        if panel.top_z_m > H + 1e-9:
            problems.append(
                (
                    f"cover.panels[{i}].top_z_m",
                    f"{panel.top_z_m} m is above the outline's height {H} m",
                )
            )
        if panel.kind == PanelKind.RAISED and panel.top_z_m <= pack.top_z_m:
            problems.append(
                (
                    f"cover.panels[{i}].top_z_m",
                    f"a raised panel at {panel.top_z_m} m is not above the main panel's top {pack.top_z_m} m",
                )
            )
        if panel.kind == PanelKind.RECESS and panel.top_z_m >= pack.top_z_m:
            problems.append(
                (
                    f"cover.panels[{i}].top_z_m",
                    f"a recess at {panel.top_z_m} m is not below the main panel's top {pack.top_z_m} m",
                )
            )
    types: dict[str, int] = {}
    for i, t in enumerate(pack.fastener_types):
        if t.name in types:
            problems.append(
                (
                    f"fastener_types[{i}].name",
                    f"duplicate type '{t.name}' (first at fastener_types[{types[t.name]}])",
                )
            )
        else:
            types[t.name] = i
    steps: dict[str, int] = {}
    for i, s in enumerate(pack.steps):
        if s.id in steps:
            problems.append(
                (f"steps[{i}].id", f"duplicate step id '{s.id}' (first at steps[{steps[s.id]}])")
            )
        else:
            steps[s.id] = i
        for j, part in enumerate(s.parts):
            if part.fastener_type is not None and part.fastener_type not in types:
                problems.append(
                    (
                        f"steps[{i}].parts[{j}].fastener_type",
                        f"unknown type '{part.fastener_type}'; types are {list(types)}",
                    )
                )
    covers = [i for i, s in enumerate(pack.steps) if s.removes_cover]
    for i in covers[1:]:
        problems.append(
            (f"steps[{i}].removes_cover", f"the cover is removed once, by steps[{covers[0]}]")
        )
    cover_at = covers[0] if covers else None
    bad_group: set[int] = set()
    for g, group in enumerate(pack.fasteners):
        names = [group.type] if group.type is not None else group.types
        for j, name in enumerate(names):
            if name not in types:
                where = (
                    f"fasteners[{g}].type"
                    if group.type is not None
                    else f"fasteners[{g}].types[{j}]"
                )
                problems.append((where, f"unknown fastener type '{name}'; types are {list(types)}"))
                bad_group.add(g)
        if group.step not in steps:
            problems.append(
                (f"fasteners[{g}].step", f"unknown step '{group.step}'; steps are {list(steps)}")
            )
        elif cover_at is not None and steps[group.step] >= cover_at:
            problems.append(
                (
                    f"fasteners[{g}].step",
                    f"step '{group.step}' is not before the step that removes the cover ('{pack.steps[cover_at].id}'): "
                    "the fastener groups are on the cover",
                )
            )
        if isinstance(group, GridPattern) and not group.region.within(hx, hy):
            problems.append(
                (
                    f"fasteners[{g}].region",
                    f"reaches outside the outline (|x| <= {hx} m, |y| <= {hy} m)",
                )
            )
            bad_group.add(g)
        elif isinstance(group, PointsPattern):
            for k, (x, y) in enumerate(group.points):
                if abs(x) > hx or abs(y) > hy:
                    problems.append(
                        (
                            f"fasteners[{g}].points[{k}]",
                            f"({x}, {y}) m lies outside the outline (|x| <= {hx} m, |y| <= {hy} m)",
                        )
                    )
                    bad_group.add(g)
        elif isinstance(group, RimPattern):
            if group.inset_m >= min(hx, hy):
                problems.append(
                    (f"fasteners[{g}].inset_m", f"{group.inset_m} m is past the pack's centre line")
                )
                bad_group.add(g)
            elif not _positions(pack, group):
                problems.append(
                    (f"fasteners[{g}].corner_m", "leaves no room for a fastener on any side")
                )
                bad_group.add(g)
    # fasteners too close to each other: one problem per offending fastener, naming the first
    pts: list[tuple[str, float, float]] = []
    for g, group in enumerate(pack.fasteners):
        if g in bad_group:
            continue
        for k, (x, y) in enumerate(_positions(pack, group)):
            where = _fastener_path(group, g, k)
            clash = next(
                (p for p, px, py in pts if math.hypot(px - x, py - y) < MIN_FASTENER_SPACING_M),
                None,
            )
            if clash is not None:
                problems.append(
                    (
                        where,
                        f"fastener at ({x:.3f}, {y:.3f}) m is within {MIN_FASTENER_SPACING_M * 1e3:.0f} mm of {clash}",
                    )
                )
            else:
                pts.append((where, x, y))
        if len(pts) > 5000:
            problems.append((f"fasteners[{g}]", "more than 5000 fasteners on one pack"))
            break
    return problems


def _fastener_path(group, g: int, k: int) -> str:
    if isinstance(group, PointsPattern):
        return f"fasteners[{g}].points[{k}]"
    return f"fasteners[{g}] (fastener {k})"
