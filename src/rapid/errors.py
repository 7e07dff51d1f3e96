"""The project's exception hierarchy.

Every error raised on purpose by RAPID derives from `RapidError`. Messages name the field or byte at
fault, the value seen and, where there is one, the fix.
"""

from __future__ import annotations

__all__ = [
    "RapidError",
    "ConfigError",
    "ValidationError",
    "PlanError",
    "StoreError",
    "StateTransitionError",
    "EvidenceRequiredError",
    "KinematicsError",
    "UnreachableError",
    "WorkspaceViolation",
    "PlanningError",
    "DeviceError",
    "DeviceNotConnectedError",
    "DeviceTimeoutError",
    "ProtocolError",
    "DeviceFault",
    "format_path",
]


class RapidError(Exception):
    """Base class of every error RAPID raises deliberately."""


class ConfigError(RapidError):
    """A configuration (cell.toml, environment, flags) is invalid."""


class ValidationError(RapidError, ValueError):
    """Input failed validation. `path` is the JSON/TOML path at fault, e.g. `steps[1].parts[3].pose`."""

    def __init__(self, message: str, path: str = "", errors: list[tuple[str, str]] | None = None):
        self.path = path
        self.errors = errors or ([(path, message)] if path else [])
        super().__init__(f"{path}: {message}" if path else message)


class PlanError(ValidationError):
    """A disassembly plan is malformed or inconsistent."""


class StoreError(RapidError):
    """The store cannot do what was asked (missing record, schema mismatch, I/O)."""


class StateTransitionError(StoreError):
    """A part state change that the state machine does not allow."""


class EvidenceRequiredError(StateTransitionError):
    """Marking a part removed needs sensor evidence (or an operator override with a reason)."""


class KinematicsError(RapidError):
    """A kinematics query is malformed (wrong shape, non-finite values)."""


class UnreachableError(KinematicsError):
    """No valid configuration reaches the requested pose."""


class WorkspaceViolation(RapidError, ValueError):
    """A motion target lies outside the cell's workspace envelope or limits; nothing was moved."""


class PlanningError(RapidError):
    """A motion planner found no valid path within its budget."""


class DeviceError(RapidError):
    """A device (gantry, arm, nut-runner, camera) failed."""


class DeviceNotConnectedError(DeviceError):
    """The device is used before `connect()` or after `disconnect()`."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time."""


class ProtocolError(DeviceError):
    """A wire-protocol frame is malformed or unexpected."""


class DeviceFault(DeviceError):
    """The device reported a fault (stall, encoder fault, limit)."""


def format_path(loc: tuple[object, ...]) -> str:
    """A validation error location as a JSON/TOML path: `("steps", 1, "pose")` -> `steps[1].pose`."""
    out = ""
    for item in loc:
        if isinstance(item, int):
            out += f"[{item}]"
        else:
            out += ("." if out else "") + str(item)
    return out or "<root>"
