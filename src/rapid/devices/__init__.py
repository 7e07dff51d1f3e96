"""rapid.devices: device interfaces (Arm, Gantry, NutRunner, Camera) and the real drivers.

Interfaces live in `rapid.devices.interfaces`; target validation in `rapid.devices.limits`.
"""

from rapid.devices.interfaces import (
    Arm,
    Camera,
    CurrentBuffer,
    CurrentTrace,
    Device,
    Direction,
    Gantry,
    GantryStatus,
    JointTrajectory,
    NutRunner,
    NutRunnerStatus,
    RGBDFrame,
)

__all__ = [
    "Arm",
    "Camera",
    "CurrentBuffer",
    "CurrentTrace",
    "Device",
    "Direction",
    "Gantry",
    "GantryStatus",
    "JointTrajectory",
    "NutRunner",
    "NutRunnerStatus",
    "RGBDFrame",
]
