"""The published JSON Schema of a plan (`rapid plan schema`), generated from the models.

The schema checks types, ranges, enums and required fields. Rules that JSON Schema cannot express
are checked by `rapid plan validate` (and every loader): unit quaternions (|q| = 1 within
`rapid.geometry.QUAT_NORM_TOLERANCE`), unique step and part ids, `requires` naming earlier steps,
`is_removed` agreeing with `state`, fastener details only on fasteners.
"""

from __future__ import annotations

from typing import Any

from rapid.plan.models import PLAN_FORMAT, Plan
from rapid.plan.pack import PACK_FORMAT, PackDescription

__all__ = ["plan_json_schema", "pack_json_schema", "SCHEMA_ID", "PACK_SCHEMA_ID"]

SCHEMA_ID = "https://rapid-disassembly.org/schema/rapid.plan-1.json"
PACK_SCHEMA_ID = "https://rapid-disassembly.org/schema/rapid.pack-1.json"


def plan_json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of `Plan` as accepted on input."""
    schema = Plan.model_json_schema(mode="validation")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        **schema,
        "title": f"RAPID disassembly plan ({PLAN_FORMAT})",
        "description": (
            "Ordered disassembly steps, each with its interchangeable parts (tasks). Part poses "
            "are in the battery frame (world = T_world_battery @ pose), metres, unit quaternions "
            "(x, y, z, w). Also checked on load, beyond this schema: unit quaternions, unique "
            "step and part ids, 'requires' naming earlier steps, is_removed == (state == 'removed')."
        ),
    }


def pack_json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of a pack description (`PackDescription`) as accepted on input;
    the same object is a plan's `pack`."""
    schema = PackDescription.model_json_schema(mode="validation")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": PACK_SCHEMA_ID,
        **schema,
        "title": f"RAPID pack description ({PACK_FORMAT})",
        "description": (
            "One pack model: outline, the top cover's height profile and material, fastener "
            "types and patterns, disassembly steps, module grid. Battery frame, metres. Also "
            "checked on load, beyond this schema: known fastener type and step names, regions and "
            "points inside the outline, heights not above the outline's, raised panels above and "
            "recesses below the main panel, one cover step after the fastener groups' steps, "
            "fasteners at least 25 mm apart."
        ),
    }
