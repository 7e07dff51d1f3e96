"""The cell as an MCP server (the official `mcp` SDK's FastMCP), in two profiles.

- `generic`: the cell's services the way a ROS 2 MCP bridge exposes them
  (`rapid.agent.services`): `list_services`, `get_service_details(service)`,
  `call_service(service, request)`. The model must discover `/plan_to_pose_relative` and the
  inventory services by itself (the paper's MCP condition).
- `tools`: the explicit tools of `rapid.agent.toolbox`, one MCP tool each.

Tool annotations (MCP `ToolAnnotations`) say what a tool does to the world: `readOnlyHint`,
`destructiveHint`, `idempotentHint`, `openWorldHint`; `_meta["rapid/moves_robot"]` is true for
every tool that may command a motion (for `call_service`, the moving services are listed in
`_meta["rapid/moving_services"]`). Transports: stdio (`serve_stdio`) and streamable HTTP
(`rapid.agent.http`).
"""

from __future__ import annotations

import inspect
import json
from typing import Annotated, Any

from pydantic import Field, WithJsonSchema

from rapid.agent.services import ServiceCatalogue
from rapid.agent.toolbox import TOOL_DEFS, CellTools, ParamDef, ToolDef
from rapid.errors import ValidationError

__all__ = ["PROFILES", "MOVES_ROBOT_META", "build_server", "serve_stdio"]

PROFILES = ("generic", "tools")
MOVES_ROBOT_META = "rapid/moves_robot"

_INSTRUCTIONS = {
    "generic": (
        "RAPID battery-disassembly cell. The robot's services are listed by list_services, "
        "described by get_service_details and called by call_service with a JSON request. "
        "World frame: x forward along the gantry rail, y left, z up, metres. What is left to do "
        "comes from the plan's parts and their states: /plan/get_remaining_work."
    ),
    "tools": (
        "RAPID battery-disassembly cell: explicit tools to read the robot and the plan, move the "
        "tool, scan, remove parts (verified by sensors) and ask the operator. What is left to do "
        "comes from the plan's parts and their states: get_remaining_work."
    ),
}


def _schema(p: ParamDef) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": p.type}
    if p.type == "array":
        schema["items"] = {"type": p.items or "string"}
    if p.nullable:
        schema = {"anyOf": [schema, {"type": "null"}]}
    return schema


def _annotation(p: ParamDef) -> Any:
    """The argument's JSON schema as the client sees it, with no coercion behind it: the value
    reaches the tool as sent, and the tool's bounds (`rapid.bounds`) decide (a string or a
    boolean is not a number)."""
    return Annotated[Any, WithJsonSchema(_schema(p)), Field(description=p.description)]


def _tool_function(tools: CellTools, d: ToolDef):
    """A function with `d`'s typed signature that forwards to `tools.call`."""

    def fn(**kwargs: Any) -> str:
        args = {k: v for k, v in kwargs.items() if not (v is None and d.params[k].nullable)}
        return tools.call(d.name, args)

    params = [
        inspect.Parameter(
            k,
            inspect.Parameter.KEYWORD_ONLY,
            annotation=_annotation(p),
            default=None if p.nullable else inspect.Parameter.empty,
        )
        for k, p in d.params.items()
    ]
    fn.__signature__ = inspect.Signature(params, return_annotation=str)  # type: ignore[attr-defined]
    fn.__name__ = d.name
    fn.__doc__ = d.description
    return fn


def build_server(
    tools: CellTools,
    profile: str = "generic",
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    allowed_origins: list[str] | None = None,
):
    """A FastMCP server over `tools` in `profile` (`generic` or `tools`). `host`, `port` and
    `allowed_origins` matter only for the HTTP transport (see `rapid.agent.http`)."""
    from mcp.server.fastmcp import FastMCP
    from mcp.server.transport_security import TransportSecuritySettings
    from mcp.types import ToolAnnotations

    if profile not in PROFILES:
        raise ValidationError(f"profile must be one of {PROFILES}, got {profile!r}", "profile")
    origins = list(allowed_origins or []) + [
        "http://127.0.0.1:*",
        "http://localhost:*",
        "http://[::1]:*",
    ]
    security = TransportSecuritySettings(
        enable_dns_rebinding_protection=True,
        allowed_hosts=["127.0.0.1:*", "localhost:*", "[::1]:*", f"{host}:*"],
        allowed_origins=origins,
    )
    server = FastMCP(
        "rapid",
        instructions=_INSTRUCTIONS[profile],
        host=host,
        port=port,
        transport_security=security,
        log_level="WARNING",
    )
    if profile == "tools":
        for d in TOOL_DEFS.values():
            server.add_tool(
                _tool_function(tools, d),
                name=d.name,
                title=d.name.replace("_", " "),
                description=d.description,
                annotations=ToolAnnotations(
                    title=d.name.replace("_", " "),
                    readOnlyHint=d.read_only,
                    destructiveHint=d.destructive,
                    idempotentHint=d.read_only,
                    openWorldHint=False,
                ),
                meta={MOVES_ROBOT_META: d.moves_robot},
                structured_output=False,
            )
        return server

    catalogue = ServiceCatalogue(tools)

    def list_services() -> str:
        """List the robot's services (name and type). Use get_service_details to see a
        service's request fields, then call_service to call it."""
        return json.dumps({"services": catalogue.list_services()})

    def get_service_details(
        service: Annotated[str, Field(description="the service name, e.g. '/get_robot_state'")],
    ) -> str:
        """Describe one service: what it does, its request fields and whether it moves the
        robot."""
        try:
            return json.dumps(catalogue.details(service))
        except ValidationError as exc:
            return json.dumps({"success": False, "message": str(exc)})

    def call_service(
        service: Annotated[str, Field(description="the service name, e.g. '/get_robot_state'")],
        request: Annotated[
            str,
            Field(
                description='the request as JSON text, e.g. \'{"dx": 0.2, "dy": 0, "dz": 0}\'; '
                "'{}' when the service takes no fields (see get_service_details)"
            ),
        ] = "{}",
    ) -> str:
        """Call a service by name with a JSON request; returns the service's JSON response
        (`success`, `message` and its fields)."""
        return json.dumps(catalogue.call(service, request), default=str)

    moving = sorted(s for s in catalogue.names() if catalogue.details(s)["moves_robot"])
    server.add_tool(
        list_services,
        annotations=ToolAnnotations(
            title="list services", readOnlyHint=True, idempotentHint=True, openWorldHint=False
        ),
        meta={MOVES_ROBOT_META: False},
        structured_output=False,
    )
    server.add_tool(
        get_service_details,
        annotations=ToolAnnotations(
            title="get service details", readOnlyHint=True, idempotentHint=True, openWorldHint=False
        ),
        meta={MOVES_ROBOT_META: False},
        structured_output=False,
    )
    server.add_tool(
        call_service,
        annotations=ToolAnnotations(
            title="call service",
            readOnlyHint=False,
            destructiveHint=True,
            idempotentHint=False,
            openWorldHint=False,
        ),
        meta={MOVES_ROBOT_META: True, "rapid/moving_services": moving},
        structured_output=False,
    )
    return server


def serve_stdio(server) -> None:
    """Serve `server` on stdin/stdout until the client closes the stream."""
    server.run("stdio")
