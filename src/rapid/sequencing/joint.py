"""Task configurations for the joint-space cost: the closed-form IK's choice per task pose."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rapid.errors import ConfigError

if TYPE_CHECKING:
    from rapid.cell.spec import CellSpec

__all__ = ["task_configurations"]


def task_configurations(
    T_world_tcp: np.ndarray, q_depot: np.ndarray, *, spec: CellSpec | None = None
) -> np.ndarray:
    """The configuration `(n, 7)` the gantry IK chooses for each task pose `(n, 4, 4)`."""
    try:
        from rapid.kinematics import GantryIK  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            "cost='joint' needs rapid.kinematics.GantryIK (the closed-form IK), which is not "
            "available; use cost='euclidean' or pass `configurations` (n, 7)"
        ) from exc
    raise NotImplementedError
