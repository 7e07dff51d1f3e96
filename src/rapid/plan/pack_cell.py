"""A pack description seen by the cell: `cell_for_pack` (the cell with the pack's outline) and
`cover_collision_boxes` (the cover's height profile for a collision model)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rapid.cell.spec import CellSpec

if TYPE_CHECKING:
    from rapid.plan.pack import PackDescription

__all__ = ["cell_for_pack", "cell_for_plan", "cover_collision_boxes"]


def cell_for_pack(spec: CellSpec, pack: PackDescription | None) -> CellSpec:
    """The cell `spec` with this pack's outline, model, mass and voltage in `spec.battery` (the
    placement and the table stay the cell's); `spec` itself when `pack` is None or already agrees.
    The code that sizes things from `spec.battery` (scan views, the collision model's pack box,
    the report's cover map) then follows the pack."""
    if pack is None:
        return spec
    b = spec.battery
    update = {"size_m": pack.outline.size_m, "model": pack.id}
    if pack.mass_kg is not None:
        update["mass_kg"] = pack.mass_kg
    if pack.voltage_v is not None:
        update["voltage_v"] = pack.voltage_v
    if all(getattr(b, k) == v for k, v in update.items()):
        return spec
    return spec.model_copy(update={"battery": b.model_copy(update=update)})


def cell_for_plan(spec: CellSpec, plan) -> CellSpec:
    """`cell_for_pack(spec, plan.pack)` (a plan without a pack description: `spec`)."""
    return cell_for_pack(spec, getattr(plan, "pack", None))


def cover_collision_boxes(
    pack: PackDescription,
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """The cover's height profile as boxes for a collision model: (centre, half extents) in the
    battery frame [m]. The footprint is cut at every edge of the flange band and of the panels, so
    each cell has one height (`surface_z` at its centre); each box runs from 12 mm (the cover's
    thickness in `rapid.cell.mjcf`) below the lowest level up to its cell's height. The cell's
    collision model draws the cover as one box at the outline's height; a pack with fasteners on a
    lower flange or in a recess needs these instead (exact for the rectangles of a description)."""
    hx, hy = 0.5 * pack.outline.length_m, 0.5 * pack.outline.width_m
    xs, ys = {-hx, hx}, {-hy, hy}
    fw = pack.cover.flange_width_m
    if fw is not None:
        xs |= {-hx + fw, hx - fw}
        ys |= {-hy + fw, hy - fw}
    for p in pack.cover.panels:
        xs |= {max(-hx, p.region.x_min), min(hx, p.region.x_max)}
        ys |= {max(-hy, p.region.y_min), min(hy, p.region.y_max)}
    xs_, ys_ = sorted(xs), sorted(ys)
    cells = []
    for x0, x1 in zip(xs_[:-1], xs_[1:], strict=True):
        for y0, y1 in zip(ys_[:-1], ys_[1:], strict=True):
            if x1 - x0 < 1e-6 or y1 - y0 < 1e-6:
                continue
            z = pack.surface_z(0.5 * (x0 + x1), 0.5 * (y0 + y1))
            cells.append((x0, x1, y0, y1, float(z)))
    base = min(c[4] for c in cells) - 0.012
    return [
        (
            (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (base + z)),
            (0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (z - base)),
        )
        for x0, x1, y0, y1, z in cells
    ]
