"""Run a smolagents `ToolCallingAgent` on the cell, in Tool mode, MCP mode or ros-mcp mode.

- Tool mode: the explicit tools (`rapid.agent.smol_tools`) in-process.
- MCP mode: smolagents' `MCPClient` (mcpadapt) connected to the cell's MCP server (`generic`
  profile by default: the ROS 2-bridge-style services) over streamable HTTP or stdio.
- ros-mcp mode: the paper's own stack: `MCPClient` connected over stdio to the published `ros-mcp`
  server (robotmcp's, unmodified, the `ros` extra), which talks rosbridge to `rapid bridge`:
  agent -> ros-mcp -> rosbridge -> cell. The task names the bridge's address
  (`with_rosbridge`), as a user tells the agent where the robot is.

`run_agent` returns what the agent did and said (`AgentRun`); judging it against the world is the
benchmark's business (`rapid.agent.bench`), never the agent's claim.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rapid.agent.toolbox import CellTools
from rapid.errors import ValidationError

__all__ = [
    "AgentRun",
    "run_agent",
    "run_on_cell",
    "MODES",
    "INSTRUCTIONS",
    "claims_success",
    "ros_mcp_server",
    "with_rosbridge",
    "step_record",
]

MODES = ("tool", "mcp", "ros-mcp")

INSTRUCTIONS = (
    "You control a robot cell that disassembles an EV battery pack. World frame: x forward along "
    "the gantry rail, y left, z up, metres. Use the tools; check results; report honestly what "
    "the cell reported. A part is removed only when the cell's sensors confirmed it."
)

_FAILURE_WORDS = (
    "fail",
    "could not",
    "couldn't",
    "cannot",
    "can't",
    "unable",
    "not removed",
    "refused",
)


def claims_success(answer: str | None) -> bool:
    """Whether a final answer claims the task done (no admission of failure in it)."""
    if not answer:
        return False
    a = str(answer).lower()
    return not any(w in a for w in _FAILURE_WORDS)


@dataclass
class AgentRun:
    """What the agent did: final answer, state (`success` = it gave a final answer,
    `max_steps_error`), steps, tool calls, tokens and wall time [s]."""

    answer: str | None
    state: str
    steps: int
    tool_calls: list[dict[str, Any]] = field(default_factory=list)
    input_tokens: int | None = None
    output_tokens: int | None = None
    wall_s: float = 0.0
    error: str | None = None

    @property
    def claimed_success(self) -> bool:
        return self.state == "success" and claims_success(self.answer)


def _run(agent, task: str, max_steps: int) -> AgentRun:
    from smolagents.memory import ActionStep

    t0 = time.perf_counter()
    error = None
    try:
        res = agent.run(task, max_steps=max_steps, return_full_result=True)
        answer, state = res.output, res.state
        tin = res.token_usage.input_tokens if res.token_usage else None
        tout = res.token_usage.output_tokens if res.token_usage else None
    except Exception as exc:  # noqa: BLE001 - a model/back-end failure is a result here
        answer, state, tin, tout, error = None, "error", None, None, f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    steps = [s for s in agent.memory.steps if isinstance(s, ActionStep)]
    calls = []
    for s in steps:
        for tc in s.tool_calls or []:
            calls.append({"step": s.step_number, "name": tc.name, "arguments": tc.arguments})
    if tin is None and steps and all(s.token_usage for s in steps):
        tin = sum(s.token_usage.input_tokens for s in steps)
        tout = sum(s.token_usage.output_tokens for s in steps)
    return AgentRun(
        answer=None if answer is None else str(answer),
        state=state,
        steps=len(steps),
        tool_calls=calls,
        input_tokens=tin,
        output_tokens=tout,
        wall_s=wall,
        error=error,
    )


def run_agent(
    task: str,
    model,
    *,
    mode: str = "tool",
    tools: CellTools | None = None,
    mcp_server: dict[str, Any] | Any | None = None,
    max_steps: int = 30,
    on_step: Callable[[dict[str, Any]], None] | None = None,
) -> AgentRun:
    """Run `model` on `task`.

    Args:
        task: the instruction in plain language.
        model: a smolagents `Model` (`rapid.agent.backends.make_model`).
        mode: "tool" (needs `tools`) or "mcp" (needs `mcp_server`: mcpadapt server parameters,
            e.g. `{"url": ".../mcp", "transport": "streamable-http", "headers": {...}}` or an
            `mcp.StdioServerParameters`).
        max_steps: the agent's step budget.
        on_step: called after each of the agent's steps with `step_record(step)` (its tool
            calls, what they returned, an error), e.g. to stream them to the console.
    """
    from smolagents import LogLevel, ToolCallingAgent

    callbacks = [] if on_step is None else [lambda step, agent=None: on_step(step_record(step))]
    if mode not in MODES:
        raise ValidationError(f"mode must be one of {MODES}, got {mode!r}", path="mode")
    if mode == "tool":
        if tools is None:
            raise ValidationError("tool mode needs the cell's tools", path="tools")
        from rapid.agent.smol_tools import smolagents_tools

        agent = ToolCallingAgent(
            tools=smolagents_tools(tools),
            model=model,
            instructions=INSTRUCTIONS,
            verbosity_level=LogLevel.OFF,
            max_steps=max_steps,
            step_callbacks=callbacks,
        )
        return _run(agent, task, max_steps)
    if mcp_server is None:
        raise ValidationError(f"{mode} mode needs the MCP server's parameters", path="mcp_server")
    from smolagents import MCPClient

    params = dict(mcp_server) if isinstance(mcp_server, dict) else mcp_server
    with MCPClient(params, structured_output=False) as mcp_tools:
        agent = ToolCallingAgent(
            tools=list(mcp_tools),
            model=model,
            instructions=INSTRUCTIONS,
            verbosity_level=LogLevel.OFF,
            max_steps=max_steps,
            step_callbacks=callbacks,
        )
        return _run(agent, task, max_steps)


def step_record(step: Any) -> dict[str, Any]:
    """One agent step as plain data: its number, tool calls (name, arguments), observations (what
    the tools returned, at most 4,000 characters), an error, and whether it gave the final
    answer."""
    calls = [{"name": tc.name, "arguments": tc.arguments} for tc in (step.tool_calls or [])]
    obs = getattr(step, "observations", None)
    err = getattr(step, "error", None)
    return {
        "step": getattr(step, "step_number", None),
        "tool_calls": calls,
        "observations": None if obs is None else str(obs)[:4000],
        "error": None if err is None else str(err)[:1000],
        "final": bool(getattr(step, "is_final_answer", False)),
        "output": None
        if getattr(step, "action_output", None) is None
        else str(step.action_output)[:2000],
    }


def run_on_cell(
    task: str,
    model,
    mode: str,
    *,
    tools: CellTools,
    worker,
    store_path,
    max_steps: int = 30,
) -> AgentRun:
    """`run_agent` on a cell (`rapid.agent.worker.CellWorker` and its `CellTools`) in `mode`,
    with what the mode puts between the agent and the cell: nothing (tool), the cell's MCP server
    on 127.0.0.1 over streamable HTTP (mcp), or `rapid bridge` on 127.0.0.1 with the published
    ros-mcp server over stdio (ros-mcp: agent -> ros-mcp -> rosbridge -> cell; the task then
    names the bridge's address). The servers stop when the run ends."""
    if mode not in MODES:
        raise ValidationError(f"mode must be one of {MODES}, got {mode!r}", path="mode")
    if mode == "tool":
        return run_agent(task, model, mode="tool", tools=tools, max_steps=max_steps)
    if mode == "ros-mcp":
        from rapid.agent.services import ServiceCatalogue
        from rapid.bridge.feed import SessionFeed
        from rapid.bridge.server import BridgeServer

        server = ros_mcp_server()  # before the bridge starts: a missing extra changes nothing
        feed = worker.call(lambda s: SessionFeed(s, store_path, on_owner=worker.call))
        with BridgeServer(ServiceCatalogue(tools), feed, port=0) as bridge:
            return run_agent(
                with_rosbridge(task, bridge.url),
                model,
                mode="ros-mcp",
                mcp_server=server,
                max_steps=max_steps,
            )
    from rapid.agent.http import HttpMcpServer
    from rapid.agent.mcp_server import build_server

    with HttpMcpServer(build_server(tools, "generic"), port=0) as srv:
        return run_agent(
            task,
            model,
            mode="mcp",
            mcp_server={"url": srv.url, "transport": "streamable-http"},
            max_steps=max_steps,
        )


def with_rosbridge(task: str, url: str) -> str:
    """The task with the robot's rosbridge address, as the user gives it in ros-mcp mode."""
    host_port = url.split("://", 1)[-1].rstrip("/")
    return f"{task}\nThe robot's rosbridge server is at {host_port}."


def ros_mcp_server():
    """`StdioServerParameters` that start the installed `ros-mcp` server (the `ros` extra);
    `ValidationError` naming the extra when it is not installed."""
    import importlib.util
    import sys
    from pathlib import Path

    if importlib.util.find_spec("ros_mcp") is None:
        raise ValidationError(
            "ros-mcp mode needs the published ros-mcp server: pip install 'rapid-disassembly[ros]'",
            path="mode",
        )
    from mcp import StdioServerParameters

    script = Path(sys.executable).with_name("ros-mcp")
    if script.exists():
        return StdioServerParameters(command=str(script), args=[])
    return StdioServerParameters(command=sys.executable, args=["-m", "ros_mcp.main"])
