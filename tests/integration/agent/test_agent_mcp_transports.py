"""The MCP server through its real transports, with real MCP clients: stdio (a `rapid mcp`
subprocess) and streamable HTTP (Origin check, operator token)."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import sys

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("smolagents", reason="the agent extra is not installed")
# mcpadapt (and these tests) use the SDK's older client name
pytestmark = pytest.mark.filterwarnings("ignore:Use `streamable_http_client`:DeprecationWarning")
pytest.importorskip("mcp")

import httpx  # noqa: E402
from mcp import ClientSession, StdioServerParameters  # noqa: E402
from mcp.client.stdio import stdio_client  # noqa: E402
from mcp.client.streamable_http import streamablehttp_client  # noqa: E402

from rapid.agent.http import HttpMcpServer, _check_bind  # noqa: E402
from rapid.agent.mcp_server import MOVES_ROBOT_META, build_server  # noqa: E402
from rapid.errors import ValidationError  # noqa: E402
from rapid.run.cells import twin_session  # noqa: E402

INIT = {
    "jsonrpc": "2.0",
    "id": 1,
    "method": "initialize",
    "params": {
        "protocolVersion": "2025-06-18",
        "capabilities": {},
        "clientInfo": {"name": "test", "version": "0"},
    },
}
HEADERS = {"Accept": "application/json, text/event-stream", "Content-Type": "application/json"}


def _text(result) -> dict:
    return json.loads(result.content[0].text)


def _server_params(tmp_path, profile: str) -> StdioServerParameters:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    return StdioServerParameters(
        command=sys.executable,
        args=[
            "-m",
            "rapid.cli",
            "mcp",
            "--profile",
            profile,
            "--store",
            str(tmp_path / "s.sqlite"),
        ],
        env=env,
    )


def test_stdio_tools_profile_with_a_real_client(tmp_path):
    async def main():
        async with (
            stdio_client(_server_params(tmp_path, "tools")) as (read, write),
            ClientSession(read, write) as session,
        ):
            await session.initialize()
            tools = {t.name: t for t in (await session.list_tools()).tools}
            assert {"move_relative", "remove_parts", "get_robot_state"} <= set(tools)
            move = tools["move_relative"]
            assert move.annotations.readOnlyHint is False
            assert move.meta[MOVES_ROBOT_META] is True
            assert tools["get_robot_state"].annotations.readOnlyHint is True
            assert tools["get_robot_state"].meta[MOVES_ROBOT_META] is False
            assert tools["remove_parts"].annotations.destructiveHint is True
            s0 = _text(await session.call_tool("get_robot_state", {}))
            r = _text(await session.call_tool("move_relative", {"dx": 0.1, "dy": 0, "dz": 0}))
            assert r["ok"] is True
            assert r["tcp_after_m"][0] == pytest.approx(s0["tcp_world_m"][0] + 0.1, abs=1e-3)
            bad = _text(await session.call_tool("move_relative", {"dx": 0, "dy": 0, "dz": -0.45}))
            assert bad["ok"] is False and bad["error_type"] == "WorkspaceViolation"

    asyncio.run(main())


def test_smolagents_agent_over_stdio_generic_profile(tmp_path):
    """The scripted model drives the real smolagents loop through mcpadapt over stdio."""
    from rapid.agent.runner import run_agent
    from rapid.agent.scripted import ScriptedModel

    run = run_agent(
        "Move the robot 0.2 m forward.",
        ScriptedModel(),
        mode="mcp",
        mcp_server=_server_params(tmp_path, "generic"),
    )
    assert run.state == "success", run.error
    assert run.answer.startswith("Done"), run.answer
    names = [c["name"] for c in run.tool_calls]
    assert names[:2] == ["list_services", "get_service_details"]
    services = [
        c["arguments"].get("service") for c in run.tool_calls if c["name"] == "call_service"
    ]
    assert "/plan_to_pose_relative" in services


@pytest.fixture(scope="module")
def http_cell(tmp_path_factory):
    from rapid.agent.toolbox import CellTools
    from rapid.agent.worker import CellWorker

    path = tmp_path_factory.mktemp("mcp") / "s.sqlite"
    with CellWorker(lambda: twin_session(path, seed=1)) as worker:
        yield CellTools(worker)


def test_http_generic_profile_with_a_real_client(http_cell):
    async def main(url):
        async with (
            streamablehttp_client(url) as (read, write, _),
            ClientSession(read, write) as session,
        ):
            await session.initialize()
            tools = {t.name: t for t in (await session.list_tools()).tools}
            assert set(tools) == {"list_services", "get_service_details", "call_service"}
            call = tools["call_service"]
            assert call.meta[MOVES_ROBOT_META] is True
            assert "/plan_to_pose_relative" in call.meta["rapid/moving_services"]
            assert tools["list_services"].annotations.readOnlyHint is True
            services = _text(await session.call_tool("list_services", {}))["services"]
            assert len(services) == 40
            r = _text(
                await session.call_tool(
                    "call_service",
                    {
                        "service": "/plan_to_pose_relative",
                        "request": '{"dx": 0, "dy": 0, "dz": -0.45}',
                    },
                )
            )
            assert r["success"] is False and "outside the workspace envelope" in r["message"]

    with HttpMcpServer(build_server(http_cell, "generic"), port=0) as srv:
        assert srv.url.startswith("http://127.0.0.1:")
        asyncio.run(main(srv.url))


def test_http_refuses_a_cross_origin_request(http_cell):
    with HttpMcpServer(build_server(http_cell, "tools"), port=0) as srv:
        evil = httpx.post(srv.url, json=INIT, headers=HEADERS | {"Origin": "http://evil.example"})
        assert evil.status_code == 403
        assert "not allowed" in evil.json()["error"]["message"]
        rebinding = httpx.post(
            srv.url, json=INIT, headers=HEADERS | {"Origin": "http://127.0.0.1.evil.example:80"}
        )
        assert rebinding.status_code == 403
        same = httpx.post(
            srv.url, json=INIT, headers=HEADERS | {"Origin": f"http://127.0.0.1:{srv.port}"}
        )
        assert same.status_code == 200


def _lan_ip() -> str | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("10.255.255.255", 1))  # no packet is sent
        ip = s.getsockname()[0]
    except OSError:
        return None
    finally:
        s.close()
    return None if ip.startswith("127.") else ip


def test_remote_binding_needs_an_operator_token(http_cell):
    for host in ("0.0.0.0", "192.168.1.20", "::"):
        with pytest.raises(ValidationError, match="operator token"):
            _check_bind(host, None)
    with pytest.raises(ValidationError, match="16 characters"):
        _check_bind("0.0.0.0", "short")
    token = "t0ken-for-the-operator-0123456789"
    host = _lan_ip() or "127.0.0.1"
    with HttpMcpServer(
        build_server(http_cell, "tools", host=host), host=host, port=0, token=token
    ) as srv:
        assert httpx.post(srv.url, json=INIT, headers=HEADERS).status_code == 401
        wrong = httpx.post(srv.url, json=INIT, headers=HEADERS | {"Authorization": "Bearer nope"})
        assert wrong.status_code == 401

        async def main():
            auth = {"Authorization": f"Bearer {token}"}
            async with (
                streamablehttp_client(srv.url, headers=auth) as (read, write, _),
                ClientSession(read, write) as session,
            ):
                await session.initialize()
                r = _text(await session.call_tool("get_robot_state", {}))
                assert r["ok"] is True

        asyncio.run(main())


def test_cli_refuses_a_remote_bind_without_token(tmp_path, capsys, monkeypatch):
    from rapid.cli import main

    monkeypatch.delenv("RAPID_OPERATOR_TOKEN", raising=False)
    rc = main(["mcp", "--http", "--host", "0.0.0.0", "--store", str(tmp_path / "s.sqlite")])
    assert rc == 2
    assert "operator token" in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()  # refused before anything was built
