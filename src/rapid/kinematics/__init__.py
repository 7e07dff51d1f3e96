"""Kinematics of the 7-DoF chain q = [gantry_m, j1..j6]: FK, Jacobian, manipulability, closed-form
UR IK, the gantry enumeration (`GantryIK`) and the KDL iterative baseline (Orocos KDL or a Python
re-implementation)."""

from rapid.kinematics.fk import (
    arm_link_transforms,
    check_q,
    dh_transform,
    fk_tcp,
    forward_kinematics,
)
from rapid.kinematics.gantry import (
    DEFAULT_GANTRY_OFFSETS_M,
    GantryIK,
    IKBatchResult,
    IKFilters,
    IKResult,
    IKWeights,
)
from rapid.kinematics.jacobian import jacobian, manipulability, ur_gantry_manipulability
from rapid.kinematics.kdl_baseline import KdlNrJlSolver, KdlResult
from rapid.kinematics.ur_ik import URAnalyticIK, nearest_representatives, ur_ik, ur_ik_batch

__all__ = [
    "DEFAULT_GANTRY_OFFSETS_M",
    "GantryIK",
    "IKBatchResult",
    "IKFilters",
    "IKResult",
    "IKWeights",
    "KdlNrJlSolver",
    "KdlResult",
    "URAnalyticIK",
    "arm_link_transforms",
    "check_q",
    "dh_transform",
    "fk_tcp",
    "forward_kinematics",
    "jacobian",
    "manipulability",
    "nearest_representatives",
    "ur_ik",
    "ur_gantry_manipulability",
    "ur_ik_batch",
]
