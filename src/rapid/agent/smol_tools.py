"""The explicit tools as smolagents `Tool` objects (Tool mode).

    from rapid.agent.smol_tools import smolagents_tools
    agent = ToolCallingAgent(tools=smolagents_tools(cell_tools), model=model)

Each tool forwards to `CellTools.call`, so arguments are checked there and errors come back to the
model as messages. `tool.moves_robot` mirrors the MCP annotation.
"""

from __future__ import annotations

from typing import Any

from rapid.agent.toolbox import TOOL_DEFS, CellTools, ToolDef

__all__ = ["smolagents_tools", "smolagents_inputs"]


def smolagents_inputs(d: ToolDef) -> dict[str, dict[str, Any]]:
    """The tool's arguments in smolagents' `inputs` form."""
    out: dict[str, dict[str, Any]] = {}
    for name, p in d.params.items():
        entry: dict[str, Any] = {"type": p.type, "description": p.description}
        if p.nullable:
            entry["nullable"] = True
        if p.items:
            entry["items"] = {"type": p.items}
        out[name] = entry
    return out


def smolagents_tools(tools: CellTools, names: list[str] | None = None) -> list:
    """smolagents tools for `names` (default: all of `TOOL_DEFS`), bound to `tools`."""
    from smolagents import Tool

    class CellTool(Tool):
        skip_forward_signature_validation = True
        output_type = "string"

        def __init__(self, d: ToolDef) -> None:
            self.name = d.name
            self.description = d.description
            self.inputs = smolagents_inputs(d)
            self.moves_robot = d.moves_robot
            self._def = d
            super().__init__()
            self.is_initialized = True

        def forward(self, **kwargs: Any) -> str:  # type: ignore[override]
            args = {k: v for k, v in kwargs.items() if not (v is None and k in self._def.params)}
            return tools.call(self.name, args)

    chosen = list(TOOL_DEFS) if names is None else names
    return [CellTool(TOOL_DEFS[n]) for n in chosen]
