"""Task configurations for the joint-space cost: the closed-form gantry IK's choice per pose.

Each task's configuration is `GantryIK(spec).solve_batch(T_world_tcp, q_depot).best`: the
lowest-cost valid solution (the paper's `w_J d_J + w_P / d_ee + w_A / A`) seen from the depot
configuration. Every task is seeded from the depot, not from its predecessor, so the configurations
(and the cost matrix) do not depend on the order being searched for; the executor re-solves the IK
from the actual previous configuration when it moves. Pass `configurations` to `order_tasks` to
use other choices.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rapid.errors import UnreachableError

if TYPE_CHECKING:
    from rapid.cell.spec import CellSpec
    from rapid.kinematics import GantryIK

__all__ = ["task_configurations"]


def task_configurations(
    T_world_tcp: np.ndarray,
    q_depot: np.ndarray,
    *,
    spec: CellSpec | None = None,
    ik: GantryIK | None = None,
) -> np.ndarray:
    """The configurations `(n, 7)` `[gantry_m, j1..j6]` the gantry IK chooses for task poses
    `T_world_tcp` `(n, 4, 4)` from `q_depot` `(7,)`. `ik` defaults to `GantryIK(spec)`.

    Raises `UnreachableError` naming the first task with no valid solution.
    """
    from rapid.cell.spec import CellSpec
    from rapid.kinematics import GantryIK

    T = np.asarray(T_world_tcp, dtype=float)
    if len(T) == 0:
        return np.empty((0, 7))
    solver = ik or GantryIK(spec or CellSpec.default())
    result = solver.solve_batch(T, np.asarray(q_depot, dtype=float))
    missing = np.flatnonzero(~result.found)
    if len(missing):
        i = int(missing[0])
        raise UnreachableError(
            f"targets[{i}]: no valid IK solution for the TCP at "
            f"{np.round(T[i, :3, 3], 4).tolist()} m ({len(missing)} of {len(T)} tasks unreachable)"
        )
    return result.best.copy()
