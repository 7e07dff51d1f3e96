"""The one description of the cell: `CellSpec`, its TOML form and the URDF export."""

from rapid.cell.spec import (
    ArmSpec,
    BatterySpec,
    CameraIntrinsics,
    CameraSpec,
    CellSpec,
    DevicesSpec,
    DHRow,
    GantrySpec,
    SafetySpec,
    ToolSpec,
    WorkspaceEnvelope,
)

__all__ = [
    "ArmSpec",
    "BatterySpec",
    "CameraIntrinsics",
    "CameraSpec",
    "CellSpec",
    "DHRow",
    "DevicesSpec",
    "GantrySpec",
    "SafetySpec",
    "ToolSpec",
    "WorkspaceEnvelope",
]
