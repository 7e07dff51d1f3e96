"""The top cover's geometry, from the pack description (`rapid.plan.pack`) and where the plan's
parts sit.

A cover is a sheet: a perimeter flange, through which the rim fasteners go into the tray's rim, a
main panel inside it, and the description's panels (raised, steps, recesses) at their own heights;
its material and colour are the description's. The Ioniq 5 pack's cover (and any plan without a
description: the cell's `spec.battery.size_m` outline) is dark painted steel: a raised central
panel with stiffening beads and a flange lower than the panel. Where the description leaves the
flange's height or width out (`null`, as the Ioniq 5's does), they are taken from the parts that sit
in the perimeter band (so fasteners sit on it); the main panel's top is the description's (default:
the pack's height). All in the `battery` frame [m].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.plan.pack import PackDescription
from rapid.twin.appearance import nominal_height_m

__all__ = [
    "CoverGeometry",
    "PanelGeometry",
    "cover_geometry",
    "FINISH_OF",
    "FLANGE_WIDTH_M",
    "PERIMETER_SEARCH_M",
    "SHEET_M",
]

FINISH_OF = {"painted": "dark", "steel": "steel", "aluminium": "aluminium", "composite": "plastic"}
"""The description's cover finish -> the twin's material (`rapid.twin.appearance.FINISH_MATERIAL`)."""

FLANGE_WIDTH_M = 0.05
"""Narrowest perimeter flange of the cover (and the tray's rim width) [m]."""
PERIMETER_SEARCH_M = 0.15
"""Parts this close to the outline, at the pack's height, sit on the flange [m]."""
SHEET_M = 0.0015
"""Sheet thickness of the cover [m]."""
_DEFAULT_DROP_M = 0.012
_MAX_LIP_M = 0.03
_WALL_M = 0.02  # horizontal run of the panel's side wall


@dataclass(frozen=True)
class PanelGeometry:
    """A panel of the cover at its own height: kind (`raised`, `step`, `recess`), its rectangle and
    its top surface's height, in the `battery` frame [m]."""

    name: str
    kind: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    top_z: float

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


@dataclass(frozen=True)
class CoverGeometry:
    """The cover in the `battery` frame [m].

    length_m, width_m: outline; top_z: the raised panel's top surface; flange_z: the flange's top
    surface; flange_width_m: the flange band's width; interior_z: the surface inside the pack
    (module tops) that interior parts sit on once the cover is off.
    """

    length_m: float
    width_m: float
    top_z: float
    flange_z: float
    flange_width_m: float
    interior_z: float
    lip_m: float = 0.0
    panels: tuple[PanelGeometry, ...] = ()
    rgba: tuple[float, float, float, float] = (0.045, 0.05, 0.055, 1.0)
    finish: str = "dark"
    beads: bool = True
    warning_label: bool = True

    @property
    def outer_half_extents(self) -> tuple[float, float]:
        """Half length and width of the flange's outer edge (the outline plus the lip) [m]."""
        return 0.5 * self.length_m + self.lip_m, 0.5 * self.width_m + self.lip_m

    @property
    def panel_half_extents(self) -> tuple[float, float]:
        """Half length and width of the raised panel's top [m]."""
        inset = self.flange_width_m + _WALL_M
        return 0.5 * self.length_m - inset, 0.5 * self.width_m - inset

    def in_flange_band(self, p_battery: np.ndarray) -> bool:
        x, y = abs(float(p_battery[0])), abs(float(p_battery[1]))
        hx, hy = 0.5 * self.length_m, 0.5 * self.width_m
        inside = x <= hx + 0.01 and y <= hy + 0.01
        return inside and (
            x >= hx - self.flange_width_m - 0.01 or y >= hy - self.flange_width_m - 0.01
        )

    def is_under(self, p_battery: np.ndarray) -> bool:
        """Whether a point lies inside the pack under the cover: within the panel's footprint and
        nearer the module tops than the cover's surface [m]."""
        hx, hy = self.panel_half_extents
        p = np.asarray(p_battery, dtype=float)
        mid = 0.5 * (self.interior_z + min(self.flange_z, self.top_z))
        return bool(abs(p[0]) < hx and abs(p[1]) < hy and p[2] < mid)

    def surface_z(self, x: float, y: float) -> float | None:
        """Height of the cover's top surface at (x, y) (None: off the pack) [m]."""
        hx, hy = self.outer_half_extents
        if abs(x) > hx or abs(y) > hy:
            return None
        for panel in reversed(self.panels):
            if panel.contains(x, y):
                return panel.top_z
        px, py = self.panel_half_extents
        if abs(x) <= px + _WALL_M and abs(y) <= py + _WALL_M:
            return self.top_z
        return self.flange_z


def cover_geometry(
    spec: CellSpec,
    parts: Sequence[tuple[str, np.ndarray]],
    pack: PackDescription | None = None,
) -> CoverGeometry:
    """The cover for a pack (`pack`; None: the cell's outline and the Ioniq 5's dark cover) and the
    parts' (look, nominal `T_battery_part`).

    Perimeter parts are those within `PERIMETER_SEARCH_M` of the outline at about the flange's
    height (the description's, else the pack's height). Unless the description gives them, the
    flange is as wide as needed to carry all of them (at least `FLANGE_WIDTH_M`, the farthest one
    plus 2 cm clearance to the panel's wall) at the median height of their seats (part top minus
    the look's height); its lip reaches past the outline as far as they do.
    """
    if pack is None:
        L, W, H = spec.battery.size_m
        top, given_flange, given_width, depth = H, None, None, 0.06
    else:
        L, W, H = pack.outline.size_m
        top, depth = pack.top_z_m, pack.interior.depth_m
        given_flange, given_width = pack.cover.flange_z_m, pack.cover.flange_width_m
    z_ref = given_flange if given_flange is not None else top
    seats, inset, overhang, under_z = [], [FLANGE_WIDTH_M - 0.02], [0.0], []
    for label, T in parts:
        p = np.asarray(T, dtype=float)[:3, 3]
        z_seat = p[2] - nominal_height_m(label)
        from_edge = min(0.5 * L - abs(p[0]), 0.5 * W - abs(p[1]))
        if (
            -_MAX_LIP_M <= from_edge <= PERIMETER_SEARCH_M
            and z_ref - 0.05 <= z_seat <= z_ref + 0.005
        ):
            seats.append(z_seat)
            inset.append(from_edge)
            overhang.append(-from_edge)
        elif from_edge > PERIMETER_SEARCH_M and z_seat < top - 0.02:
            under_z.append(z_seat)
    if given_flange is not None:
        flange_z = float(given_flange)
    else:
        flange_z = float(np.median(seats)) if seats else top - _DEFAULT_DROP_M
        flange_z = min(flange_z, top - 0.004)
    if given_width is not None:
        width = float(given_width)
    else:
        width = float(np.clip(max(inset) + 0.02, FLANGE_WIDTH_M, 0.2))
    interior_z = float(np.median(under_z)) if under_z else top - depth
    lip = float(np.clip(max(overhang) + 0.012, 0.0, _MAX_LIP_M)) if seats else 0.0
    geometry = CoverGeometry(
        L, W, top, flange_z, width, min(interior_z, flange_z - 0.01), lip_m=lip
    )
    if pack is None:
        return geometry
    m = pack.cover.material
    return replace(
        geometry,
        panels=tuple(
            PanelGeometry(
                p.name,
                p.kind.value,
                p.region.x_min,
                p.region.x_max,
                p.region.y_min,
                p.region.y_max,
                p.top_z_m,
            )
            for p in pack.cover.panels
        ),
        rgba=tuple(float(c) for c in m.rgba),
        finish=FINISH_OF[m.finish.value],
        beads=m.beads,
        warning_label=m.warning_label,
    )
