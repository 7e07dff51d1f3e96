"""rapid.sequencing: order the tasks of a step (a TSP from the robot's configuration).

`order_tasks(targets, depot, solver=..., cost=..., closed=...) -> TaskOrder` is the entry point;
`order_matrix(W, ...)` takes any cost matrix (node 0 = depot).
"""

from rapid.sequencing.costs import JOINT_WEIGHTS, euclidean_matrix, joint_matrix, route_cost
from rapid.sequencing.exact import held_karp
from rapid.sequencing.joint import task_configurations
from rapid.sequencing.nearest import nearest_neighbour
from rapid.sequencing.order import (
    COSTS,
    DEFAULT_SOLVER,
    SOLVERS,
    TaskOrder,
    order_matrix,
    order_tasks,
)
from rapid.sequencing.parts import part_tcp_poses

__all__ = [
    "COSTS",
    "DEFAULT_SOLVER",
    "JOINT_WEIGHTS",
    "SOLVERS",
    "TaskOrder",
    "euclidean_matrix",
    "held_karp",
    "joint_matrix",
    "nearest_neighbour",
    "order_matrix",
    "order_tasks",
    "part_tcp_poses",
    "route_cost",
    "task_configurations",
]
