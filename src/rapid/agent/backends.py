"""Model back-ends, chosen by a name (flag `--model` or `RAPID_AGENT_MODEL`).

- `scripted`, `adversarial`: the deterministic models of `rapid.agent.scripted` (no network).
- `openai:<model>`: any OpenAI-compatible chat endpoint through smolagents' `OpenAIModel`
  (OpenAI, vLLM, a llama.cpp server, Ollama): base URL from `--api-base`,
  `RAPID_AGENT_API_BASE` or `OPENAI_BASE_URL`; key from `RAPID_AGENT_API_KEY` or
  `OPENAI_API_KEY` (a local server takes any key).
- `litellm:<provider/model>`: LiteLLM through smolagents' `LiteLLMModel` (needs `litellm`).
- `llama-cpp:<path.gguf>` / `smollm2`: a local GGUF model through llama-cpp-python with tool calls
  constrained by a JSON-schema grammar (`rapid.agent.local_model`; optional extra).

Prices (USD per million input / output tokens) for the cost column: `PRICES`, or
`RAPID_AGENT_PRICE_IN` / `RAPID_AGENT_PRICE_OUT`.
"""

from __future__ import annotations

import os
from typing import Any

from rapid.errors import ValidationError

__all__ = ["make_model", "model_name", "PRICES", "price_per_mtok"]

PRICES: dict[str, tuple[float, float]] = {
    "gpt-4o-mini": (0.15, 0.60),
    "gpt-4o": (2.50, 10.00),
    "gpt-4.1-mini": (0.40, 1.60),
}


def model_name(spec: str | None) -> str:
    return spec or os.environ.get("RAPID_AGENT_MODEL", "scripted")


def price_per_mtok(spec: str) -> tuple[float, float] | None:
    """(input, output) USD per million tokens, or None when unpriced."""
    if "RAPID_AGENT_PRICE_IN" in os.environ and "RAPID_AGENT_PRICE_OUT" in os.environ:
        return float(os.environ["RAPID_AGENT_PRICE_IN"]), float(os.environ["RAPID_AGENT_PRICE_OUT"])
    if spec in ("scripted", "adversarial"):
        return 0.0, 0.0
    model_id = spec.split(":", 1)[-1].split("/")[-1]
    return PRICES.get(model_id)


def make_model(
    spec: str | None = None,
    *,
    api_base: str | None = None,
    api_key: str | None = None,
    temperature: float | None = None,
    **kwargs: Any,
):
    """A smolagents `Model` for `spec` (see the module doc)."""
    spec = model_name(spec)
    if spec == "scripted":
        from rapid.agent.scripted import ScriptedModel

        return ScriptedModel()
    if spec == "adversarial":
        from rapid.agent.scripted import AdversarialModel

        return AdversarialModel()
    kind, _, model_id = spec.partition(":")
    extra: dict[str, Any] = dict(kwargs)
    if temperature is not None:
        extra["temperature"] = temperature
    base = api_base or os.environ.get("RAPID_AGENT_API_BASE") or os.environ.get("OPENAI_BASE_URL")
    key = api_key or os.environ.get("RAPID_AGENT_API_KEY") or os.environ.get("OPENAI_API_KEY")
    if kind == "openai" and model_id:
        from smolagents import OpenAIModel

        if base is None and key is None:
            raise ValidationError(
                "openai:<model> needs an endpoint: set OPENAI_API_KEY (api.openai.com) or "
                "--api-base / RAPID_AGENT_API_BASE for a local server",
                path="model",
            )
        return OpenAIModel(model_id=model_id, api_base=base, api_key=key or "none", **extra)
    if kind == "litellm" and model_id:
        try:
            import litellm  # noqa: F401
        except ImportError:
            raise ValidationError(
                "litellm:<model> needs the litellm package (pip install litellm)", path="model"
            ) from None
        from smolagents import LiteLLMModel

        return LiteLLMModel(model_id=model_id, api_base=base, api_key=key, **extra)
    if kind in ("llama-cpp", "smollm2"):
        from rapid.agent.local_model import LlamaCppToolModel

        return LlamaCppToolModel(model_path=model_id or None, **extra)
    raise ValidationError(
        f"unknown model {spec!r}: use scripted, adversarial, openai:<model>, "
        "litellm:<provider/model>, llama-cpp:<path.gguf> or smollm2",
        path="model",
    )
