"""rapid.plan: the disassembly plan (steps, parts, fasteners), its JSON I/O, schema and templates.

    from rapid.plan import Plan, Step, Part, load_plan, save_plan
    from rapid.plan.templates import ioniq5

Part poses are in the `battery` frame (`world = spec.T_world_battery() @ part.pose.matrix()`).
See docs/plan.md.
"""

from rapid.plan.io import dumps_plan, load_plan, loads_plan, plan_from_dict, save_plan
from rapid.plan.models import (
    FASTENER_KINDS,
    NOMINAL_TORQUE_NM,
    PLAN_FORMAT,
    Actor,
    Drive,
    Fastener,
    Hazard,
    Part,
    PartKind,
    PartSource,
    PartState,
    Plan,
    Step,
    ThreadSize,
)

__all__ = [
    "PLAN_FORMAT",
    "FASTENER_KINDS",
    "NOMINAL_TORQUE_NM",
    "Actor",
    "Drive",
    "Fastener",
    "Hazard",
    "Part",
    "PartKind",
    "PartSource",
    "PartState",
    "Plan",
    "Step",
    "ThreadSize",
    "dumps_plan",
    "load_plan",
    "loads_plan",
    "plan_from_dict",
    "save_plan",
]
