"""Teaching on the twin: the twin's operator at the pendant.

`teach_twin(session, part_ids)` teaches each part the way a person does: the jog target is the
head as a person sees it, off by the tool mount's slack (`rapid.twin.engagement.taught_jog_target`);
it is reached by watching the real tool and nudging until it is there
(`rapid.twin.kinematic_error.jog_command`: the cell's true kinematics, not the spec's), and then
recorded by the skills' `record_taught`: the taught pose is the spec-model pose of a configuration
at which the real socket sat on the head. The session must drive a twin cell (its `extras` hold the
world and the socket load).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from rapid.errors import PlanningError, RapidError
from rapid.skills.teach import record_taught
from rapid.twin.engagement import EngagementParams, taught_jog_target
from rapid.twin.kinematic_error import jog_command

__all__ = ["teach_twin"]


def teach_twin(session, part_ids: Iterable[str], *, seed: int = 0) -> list[str]:
    """Teach every part in `part_ids` on the twin; returns those taught (absent ones skipped)."""
    world = session.cell.extras["world"]
    params = session.cell.extras["load"].params or EngagementParams()
    rng = np.random.default_rng(seed)
    taught = []
    for pid in part_ids:
        T = taught_jog_target(world, pid, params, rng)
        if T is None:
            continue
        T_up = T.copy()
        T_up[:3, 3] += [0.0, 0.0, 0.0004]  # resting on the head
        try:
            _jog_onto(session, world, T_up)
        except RapidError:
            continue  # the operator could not jog there (out of reach): not taught
        record_taught(session, pid, operator="twin operator")
        taught.append(pid)
    return taught


def _jog_onto(session, world, T_up: np.ndarray) -> None:
    """Jog the socket onto the head. With planned motion there may be no route from where the
    arm is (pack seed 2: from nut13's configuration, the shoulder wound past -pi, to any of nut14's),
    so the operator does what one at a pendant does: back to home, and jog again from there."""
    cell = session.cell
    try:
        _, q = jog_command(world.arm_truth, cell.solve, T_up)
        cell.move_to_joints(q)
    except PlanningError:
        cell.move_to_joints(session.spec.q_home())
        _, q = jog_command(world.arm_truth, cell.solve, T_up)
        cell.move_to_joints(q)
