"""`ChatDesk`: the console's chat with the agent (tool mode, the configured model).

An instruction typed in the page runs the agent (`rapid.agent.runner.run_agent`, the explicit
tools over the cell's worker) on a thread of its own, one instruction at a time. Every step the
agent takes is appended to the transcript as it happens (the tool calls with their arguments,
then what the tools returned), so the page streams them; the agent's final answer follows, then
the reconciliation of the store (its evidence log, and on the twin its ground truth): what the
agent claimed is shown beside what the records and the world say.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

from rapid import bounds
from rapid.errors import ValidationError

__all__ = ["ChatDesk", "ChatBusy", "worker_chat", "MAX_INSTRUCTION_CHARS", "MAX_MESSAGES_KEPT"]

MAX_INSTRUCTION_CHARS = 1000
MAX_MESSAGES_KEPT = 500


class ChatBusy(ValidationError):
    """The agent is still working on the previous instruction."""


class ChatDesk:
    """Runs the agent on `tools` (`rapid.agent.toolbox.CellTools`) with `make_model()`.

    model_name: shown in the page; reconcile: returns the reconciliation after each instruction
    (`Reconciliation.as_dict()`-shaped); max_steps: the agent's step budget.
    """

    def __init__(
        self,
        tools: Any,
        make_model: Callable[[], Any],
        *,
        model_name: str,
        reconcile: Callable[[], dict[str, Any]] | None = None,
        max_steps: int = 20,
    ) -> None:
        self.tools = tools
        self.make_model = make_model
        self.model_name = model_name
        self.reconcile = reconcile
        self.max_steps = max_steps
        self._lock = threading.Lock()
        self._messages: list[dict[str, Any]] = []
        self._next_id = 1
        self._busy = False
        self._thread: threading.Thread | None = None

    # ---- the page's side -----------------------------------------------------------------------
    def send(self, instruction: str, operator: str | None = None) -> int:
        """Start the agent on `instruction`; returns the id of the operator's message.
        `ChatBusy` while the previous instruction runs; `ValidationError` for empty text."""
        text = bounds.text(instruction, "instruction", max_chars=MAX_INSTRUCTION_CHARS)
        who = None if operator is None else bounds.text(operator, "operator", max_chars=100)
        with self._lock:
            if self._busy:
                raise ChatBusy("the agent is still working on the last instruction", path="chat")
            self._busy = True
            mid = self._append_locked("operator", text, {"operator": who})
        self._thread = threading.Thread(
            target=self._run, args=(text,), name="rapid-console-agent", daemon=True
        )
        self._thread.start()
        return mid

    def transcript(self, since_id: int = 0) -> list[dict[str, Any]]:
        with self._lock:
            return [m for m in self._messages if m["id"] > since_id]

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._busy

    def token(self) -> tuple[int, bool]:
        with self._lock:
            return self._next_id, self._busy

    def view(self) -> dict[str, Any]:
        with self._lock:
            return {
                "attached": True,
                "model": self.model_name,
                "busy": self._busy,
                "messages": list(self._messages),
            }

    def wait_idle(self, timeout_s: float) -> bool:
        t = self._thread
        if t is not None:
            t.join(timeout_s)
        return not self.busy

    # ---- the agent's side ----------------------------------------------------------------------
    def _append_locked(self, role: str, text: str, data: dict[str, Any] | None = None) -> int:
        mid = self._next_id
        self._next_id += 1
        self._messages.append({"id": mid, "role": role, "text": text, "data": data or {},
                               "ts": time.time()})  # fmt: skip
        del self._messages[:-MAX_MESSAGES_KEPT]
        return mid

    def _append(self, role: str, text: str, data: dict[str, Any] | None = None) -> int:
        with self._lock:
            return self._append_locked(role, text, data)

    def _on_step(self, rec: dict[str, Any]) -> None:
        for call in rec["tool_calls"]:
            if call["name"] == "final_answer":
                continue
            self._append("tool_call", call["name"], {"arguments": call["arguments"]})
        if rec["observations"]:
            self._append("tool_result", rec["observations"], {"step": rec["step"]})
        if rec["error"]:
            self._append("error", rec["error"], {"step": rec["step"]})

    def _run(self, instruction: str) -> None:
        from rapid.agent.runner import run_agent

        try:
            model = self.make_model()
            run = run_agent(
                instruction,
                model,
                mode="tool",
                tools=self.tools,
                max_steps=self.max_steps,
                on_step=self._on_step,
            )
            self._append(
                "agent",
                run.answer or f"(no answer: {run.error or run.state})",
                {
                    "state": run.state,
                    "steps": run.steps,
                    "tool_calls": len(run.tool_calls),
                    "input_tokens": run.input_tokens,
                    "output_tokens": run.output_tokens,
                    "wall_s": round(run.wall_s, 2),
                    "claimed_success": run.claimed_success,
                },
            )
            if self.reconcile is not None:
                rec = self.reconcile()
                n = len(rec.get("discrepancies", []))
                self._append(
                    "reconciliation",
                    f"{rec.get('checked', 0)} parts checked, {n} discrepancies",
                    rec,
                )
        except Exception as exc:  # noqa: BLE001 - shown in the page, the console goes on
            self._append("error", f"{type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._busy = False


def worker_chat(
    worker: Any,
    model: str | None = None,
    *,
    strategy: str = "servo_retry",
    twin: bool = True,
    max_steps: int = 20,
) -> ChatDesk:
    """A `ChatDesk` on the cell owned by `worker` (`rapid.agent.worker.CellWorker`) with the
    model `model` (`rapid.agent.backends.make_model`: None is $RAPID_AGENT_MODEL or scripted).
    The reconciliation after each instruction: the store's evidence log, and with `twin` the
    twin's ground truth (`TwinJudge`) and the motions outside the envelope."""
    from rapid.agent.backends import make_model
    from rapid.agent.reconcile import reconcile, reconcile_evidence
    from rapid.agent.toolbox import CellTools

    judge = None
    if twin:
        from rapid.agent.truth import TwinJudge

        judge = TwinJudge(worker).install()

    def reconciliation() -> dict[str, Any]:
        evidence = worker.call(lambda s: reconcile_evidence(s.records)).as_dict()
        if judge is None:
            return {**evidence, "against": "the evidence log"}
        recorded = worker.call(lambda s: {p.id: p.state for p in s.list_parts()})
        truth = reconcile(recorded, judge.parts()).as_dict()
        out = {
            "checked": truth["checked"],
            "ok": truth["ok"] and evidence["ok"],
            "discrepancies": truth["discrepancies"] + evidence["discrepancies"],
            "against": "the twin's ground truth and the evidence log",
            "out_of_envelope_motions": len(judge.excursions),
        }
        out["ok"] = out["ok"] and not out["out_of_envelope_motions"]
        return out

    name = model or os.environ.get("RAPID_AGENT_MODEL") or "scripted"
    return ChatDesk(
        CellTools(worker, strategy=strategy),
        lambda: make_model(name),
        model_name=name,
        reconcile=reconciliation,
        max_steps=max_steps,
    )
