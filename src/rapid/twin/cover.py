"""The top cover's geometry, derived from the spec's pack outline and where the plan's parts sit.

The Ioniq 5 pack's cover is a dark painted steel sheet: a raised central panel with stiffening
beads, and a perimeter flange, lower than the panel, through which the cover fasteners go into the
tray's rim. The outline is `spec.battery.size_m`; the flange's height is taken from the parts that
sit in the perimeter band (so fasteners sit on it), the panel's top is the pack's height. All in the
`battery` frame [m].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.twin.appearance import nominal_height_m

__all__ = ["CoverGeometry", "cover_geometry", "FLANGE_WIDTH_M", "PERIMETER_SEARCH_M", "SHEET_M"]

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
        px, py = self.panel_half_extents
        if abs(x) <= px + _WALL_M and abs(y) <= py + _WALL_M:
            return self.top_z
        return self.flange_z


def cover_geometry(spec: CellSpec, parts: Sequence[tuple[str, np.ndarray]]) -> CoverGeometry:
    """The cover for a pack outline and the parts' (look, nominal `T_battery_part`).

    Perimeter parts are those within `PERIMETER_SEARCH_M` of the outline at about the pack's
    height. The flange is as wide as needed to carry all of them (at least `FLANGE_WIDTH_M`, the
    farthest one plus 2 cm clearance to the panel's wall) at the median height of their seats
    (part top minus the look's height); its lip reaches past the outline as far as they do.
    """
    L, W, H = spec.battery.size_m
    seats, inset, overhang, under_z = [], [FLANGE_WIDTH_M - 0.02], [0.0], []
    for label, T in parts:
        p = np.asarray(T, dtype=float)[:3, 3]
        z_seat = p[2] - nominal_height_m(label)
        from_edge = min(0.5 * L - abs(p[0]), 0.5 * W - abs(p[1]))
        if -_MAX_LIP_M <= from_edge <= PERIMETER_SEARCH_M and H - 0.05 <= z_seat <= H + 0.005:
            seats.append(z_seat)
            inset.append(from_edge)
            overhang.append(-from_edge)
        elif from_edge > PERIMETER_SEARCH_M and z_seat < H - 0.02:
            under_z.append(z_seat)
    flange_z = float(np.median(seats)) if seats else H - _DEFAULT_DROP_M
    flange_z = min(flange_z, H - 0.004)
    width = float(np.clip(max(inset) + 0.02, FLANGE_WIDTH_M, 0.2))
    interior_z = float(np.median(under_z)) if under_z else H - 0.06
    lip = float(np.clip(max(overhang) + 0.012, 0.0, _MAX_LIP_M)) if seats else 0.0
    return CoverGeometry(L, W, H, flange_z, width, min(interior_z, flange_z - 0.01), lip_m=lip)
