"""The paper's corridor: a box along start -> goal that the TCP position must stay inside.

Long axis along `p_goal - p_start`, length = |p_goal - p_start| + 2 x `padding_m` (0.25 m), square
cross-section of side 2 x `half_width_m` (0.5 m), centred on the midpoint (FIGURES.md, "Motion
planning"). About its long axis the box is turned so that one pair of faces is horizontal (its y
axis is horizontal; for a vertical long axis, y is world y). Frames: `world`; units: m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Corridor", "PAPER_PADDING_M", "PAPER_HALF_WIDTH_M"]

PAPER_PADDING_M = 0.25
PAPER_HALF_WIDTH_M = 0.5


@dataclass(frozen=True)
class Corridor:
    """A box `T_world_box` (4x4, centre and axes) with half extents `half_extents_m` (3,)."""

    T_world_box: np.ndarray
    half_extents_m: np.ndarray

    @classmethod
    def between(
        cls,
        p_start: np.ndarray,
        p_goal: np.ndarray,
        *,
        padding_m: float = PAPER_PADDING_M,
        half_width_m: float = PAPER_HALF_WIDTH_M,
    ) -> Corridor:
        """The corridor from `p_start` to `p_goal` (TCP positions in `world` [m])."""
        a = np.asarray(p_start, dtype=float).reshape(3)
        b = np.asarray(p_goal, dtype=float).reshape(3)
        if padding_m < 0 or half_width_m <= 0:
            raise ValueError(
                f"padding_m >= 0 and half_width_m > 0 needed, got {padding_m}, {half_width_m}"
            )
        d = b - a
        length = float(np.linalg.norm(d))
        x = d / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])
        y = np.cross([0.0, 0.0, 1.0], x)
        if np.linalg.norm(y) < 1e-6:
            y = np.array([0.0, 1.0, 0.0]) - x[1] * x
        y /= np.linalg.norm(y)
        z = np.cross(x, y)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, y, z])
        T[:3, 3] = 0.5 * (a + b)
        half = np.array([0.5 * length + padding_m, half_width_m, half_width_m])
        return cls(T, half)

    def local(self, p_world: np.ndarray) -> np.ndarray:
        """Point(s) `(..., 3)` in the box frame."""
        p = np.asarray(p_world, dtype=float)
        return (p - self.T_world_box[:3, 3]) @ self.T_world_box[:3, :3]

    def contains(self, p_world: np.ndarray, inset_m: float = 0.0) -> np.ndarray | bool:
        """Whether point(s) `(..., 3)` lie inside the box shrunk by `inset_m` on every face."""
        inside = np.all(np.abs(self.local(p_world)) <= self.half_extents_m - inset_m, axis=-1)
        return bool(inside) if np.ndim(inside) == 0 else inside

    def excursion_m(self, p_world: np.ndarray) -> np.ndarray | float:
        """How far point(s) lie outside the box (0 inside) [m]."""
        out = np.maximum(np.abs(self.local(p_world)) - self.half_extents_m, 0.0)
        e = np.linalg.norm(out, axis=-1)
        return float(e) if np.ndim(e) == 0 else e
