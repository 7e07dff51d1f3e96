"""Task poses from plan parts (`rapid.plan.models.Part`, poses in the `battery` frame)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rapid.errors import ValidationError
from rapid.geometry import rot_x

if TYPE_CHECKING:
    from rapid.cell.spec import CellSpec
    from rapid.plan.models import Part

__all__ = ["T_PART_TCP", "part_tcp_poses", "looks_like_parts"]

T_PART_TCP = rot_x(np.pi)
"""The TCP on a part: at the part's origin, its z (approach) against the part's z (out of the
surface), as the plan's frame convention says (`rapid.plan.models`)."""


def looks_like_parts(targets: object) -> bool:
    """Whether `targets` is a non-empty sequence of objects with a `pose` (plan parts)."""
    return (
        isinstance(targets, Sequence)
        and not isinstance(targets, str)
        and len(targets) > 0
        and all(hasattr(t, "pose") for t in targets)
    )


def part_tcp_poses(parts: Sequence[Part], spec: CellSpec | None = None) -> np.ndarray:
    """`T_world_tcp` `(n, 4, 4)` for removing each part: `T_world_battery @ T_battery_part @
    T_PART_TCP`. A part without a pose (not registered yet) is an error naming it."""
    from rapid.cell.spec import CellSpec

    T_world_battery = (spec or CellSpec.default()).T_world_battery()
    out = np.empty((len(parts), 4, 4))
    for i, part in enumerate(parts):
        if part.pose is None:
            raise ValidationError(
                f"part {getattr(part, 'id', '?')!r} has no pose yet; register it by a scan first",
                path=f"targets[{i}].pose",
            )
        out[i] = T_world_battery @ part.pose.matrix() @ T_PART_TCP
    return out
