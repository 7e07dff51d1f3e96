"""Motion planning for the cell: the collision model, the planners (`rrt`, `corridor`,
`straight_line`) and time parameterisation.

Public API: `MotionPlanner(spec, parts=None, cover=True).plan(q_start, goal, planner) -> MotionPlan`
and the one-call `plan_motion(spec, q_start, goal, planner)`; `CollisionModel`; `Corridor`;
`time_parameterize(spec, path) -> Trajectory`. Heavy optional stacks (OMPL, TOPP-RA) are imported
when first used.
"""

from rapid.motion.collision import DEFAULT_MARGIN_M, CollisionModel, Contact
from rapid.motion.corridor import Corridor
from rapid.motion.planner import PLANNERS, MotionPlan, MotionPlanner, plan_motion
from rapid.motion.timing import Trajectory, limit_ratios, time_parameterize

__all__ = [
    "DEFAULT_MARGIN_M",
    "PLANNERS",
    "CollisionModel",
    "Contact",
    "Corridor",
    "MotionPlan",
    "MotionPlanner",
    "Trajectory",
    "limit_ratios",
    "plan_motion",
    "time_parameterize",
]
