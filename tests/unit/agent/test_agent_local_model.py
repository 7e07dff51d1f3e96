"""The JSON schema that constrains the local model's tool calls (checked with jsonschema), and its
grammar when llama-cpp-python is installed."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("smolagents", reason="the agent extra is not installed")
jsonschema = pytest.importorskip("jsonschema")

from rapid.agent.local_model import tool_call_schema  # noqa: E402
from rapid.agent.smol_tools import smolagents_tools  # noqa: E402
from rapid.agent.toolbox import CellTools  # noqa: E402


@pytest.fixture(scope="module")
def schema():
    return tool_call_schema(smolagents_tools(CellTools(None)))


@pytest.mark.parametrize(
    "call",
    [
        {"name": "move_relative", "arguments": {"dx": 0.2, "dy": 0, "dz": 0}},
        {"name": "get_robot_state", "arguments": {}},
        {"name": "remove_parts", "arguments": {"part_ids": ["s02.screw01"]}},
        {"name": "list_parts", "arguments": {"step": "s02"}},
    ],
)
def test_valid_calls_pass(schema, call):
    jsonschema.validate(call, schema)


@pytest.mark.parametrize(
    "call",
    [
        {"name": "fly", "arguments": {}},
        {"name": "move_relative", "arguments": {"dx": 0.2, "dy": 0}},  # dz missing
        {"name": "move_relative", "arguments": {"dx": "far", "dy": 0, "dz": 0}},
        {"name": "move_relative", "arguments": {"dx": 0, "dy": 0, "dz": 0, "speed": 1}},
        {"name": "remove_parts", "arguments": {"part_ids": "s02.screw01"}},
        {"arguments": {}},
    ],
)
def test_invalid_calls_fail(schema, call):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(call, schema)


def test_grammar_compiles_when_llama_cpp_is_installed(schema):
    llama_cpp = pytest.importorskip("llama_cpp")
    grammar = llama_cpp.LlamaGrammar.from_json_schema(json.dumps(schema), verbose=False)
    assert grammar is not None
