"""Kinematics of the 7-DoF chain: FK, Jacobian, manipulability, closed-form IK."""

from rapid.kinematics.fk import (
    arm_link_transforms,
    check_q,
    dh_transform,
    fk_tcp,
    forward_kinematics,
)

__all__ = ["arm_link_transforms", "check_q", "dh_transform", "fk_tcp", "forward_kinematics"]
