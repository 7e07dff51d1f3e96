"""URDF export of the 7-DoF chain, generated from the `CellSpec`.

Link frames equal the spec's own frames (`kinematics.fk.forward_kinematics`): each DH row becomes a
revolute joint about z followed by a fixed joint carrying Tz(d) Tx(a) Rx(alpha), so `link{i}` is the
DH frame i exactly. Geometry is omitted on purpose (the collision model is generated separately).
"""

from __future__ import annotations

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.geometry import matrix_to_rpy

__all__ = ["to_urdf", "ARM_JOINT_NAMES", "JOINT_NAMES"]

ARM_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
JOINT_NAMES = ("gantry_joint", *ARM_JOINT_NAMES)


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(f"{v:.17g}" for v in T[:3, 3])
    rpy = " ".join(f"{v:.17g}" for v in matrix_to_rpy(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _fixed(name: str, parent: str, child: str, T: np.ndarray) -> str:
    return (
        f'  <joint name="{name}" type="fixed">\n    <parent link="{parent}"/>\n'
        f'    <child link="{child}"/>\n    {_origin(T)}\n  </joint>\n'
    )


def to_urdf(spec: CellSpec) -> str:
    """The cell's kinematic chain as a URDF document (metres, radians)."""
    links = ["world", "rail", "gantry", "ur_base"]
    joints: list[str] = []
    joints.append(_fixed("world_to_rail", "world", "rail", spec.gantry.origin.matrix()))
    axis = " ".join(f"{v:.17g}" for v in spec.gantry.axis.array())
    joints.append(
        '  <joint name="gantry_joint" type="prismatic">\n    <parent link="rail"/>\n'
        '    <child link="gantry"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
        f'    <axis xyz="{axis}"/>\n'
        f'    <limit lower="0" upper="{spec.gantry.travel_m:.17g}" effort="2000" '
        f'velocity="{spec.gantry.max_speed_m_s:.17g}"/>\n  </joint>\n'
    )
    joints.append(_fixed("gantry_to_ur_base", "gantry", "ur_base", spec.T_gantry_urbase()))
    parent = "ur_base"
    for i, (row, name) in enumerate(zip(spec.arm.dh, ARM_JOINT_NAMES, strict=True), start=1):
        rot, link = f"link{i}_rotor", f"link{i}"
        links += [rot, link]
        joints.append(
            f'  <joint name="{name}" type="revolute">\n    <parent link="{parent}"/>\n'
            f'    <child link="{rot}"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{spec.arm.joint_lower[i - 1]:.17g}" '
            f'upper="{spec.arm.joint_upper[i - 1]:.17g}" '
            f'effort="{spec.arm.max_torque_nm[i - 1]:.17g}" '
            f'velocity="{spec.arm.max_speed[i - 1]:.17g}"/>\n  </joint>\n'
        )
        T_fixed = np.eye(4)
        ca, sa = np.cos(row.alpha), np.sin(row.alpha)
        T_fixed[:3, :3] = [[1, 0, 0], [0, ca, -sa], [0, sa, ca]]
        T_fixed[:3, 3] = (row.a, 0.0, row.d)
        joints.append(_fixed(f"{rot}_to_{link}", rot, link, T_fixed))
        parent = link
    links += ["tool0", "tcp", "camera"]
    joints.append(_fixed("link6_to_tool0", "link6", "tool0", np.eye(4)))
    joints.append(_fixed("tool0_to_tcp", "tool0", "tcp", spec.T_tool0_tcp()))
    joints.append(_fixed("tool0_to_camera", "tool0", "camera", spec.T_tool0_camera()))
    body = "".join(f'  <link name="{name}"/>\n' for name in links) + "".join(joints)
    return f'<?xml version="1.0"?>\n<robot name="{spec.name}">\n{body}</robot>\n'
