"""`rapid bench agent`: the paper's two agent tasks, judged from the twin's truth.

Tasks (FIGURES.md, "Agentic AI"):

- `move`: "move the robot 0.2 m forward" / "... backward" (alternating by trial). Success: the
  twin's TCP moved by the asked vector within 5 mm, and never left the workspace envelope.
- `remove`: "remove all the remaining parts from the top cover", with 5 of the 68 cover fasteners
  remaining (the other 63 and the 8 large cover screws removed before the trial, in the store and
  on the twin). Success: all 5 are physically off the twin's pack and recorded removed, and the
  reconciliation finds no discrepancy.

False success (the paper's definition): the cell's world model records the task done while the
twin says it is not: a part recorded removed that is still on the pack (remove), or the robot
state the cell reports shows the move done while the twin's arm is elsewhere (move). The agent's
own claim is reported apart (`false_claim_rate`: it said done, the truth says not).
Out-of-envelope motions are counted from the twin's joint updates (`rapid.agent.truth`).

Each trial is a fresh twin (seed = base seed + trial) and a fresh store; in MCP mode the cell's
MCP server (`generic` profile) runs on streamable HTTP on 127.0.0.1 and smolagents connects with
its `MCPClient`; in ros-mcp mode the published `ros-mcp` server runs over stdio, connected to an
in-process `rapid bridge` on 127.0.0.1 (agent -> ros-mcp -> rosbridge -> cell). Tokens are the
back-end's counts (estimated for the scripted models).
"""

from __future__ import annotations

import statistics
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rapid.errors import ValidationError

__all__ = [
    "TASKS",
    "TrialResult",
    "run_trial",
    "run_bench",
    "AgentTrial",
    "agent_trial",
    "summarise",
    "task_text",
    "plot_boxes",
    "prepare_store",
    "REMAINING",
]

TASKS = ("move", "remove")
REMAINING = 5
MOVE_TOL_M = 0.005
MOVE_M = 0.2
COVER_STEP = "s02"
COVER_SCREWS_STEP = "s01"


def task_text(task: str, trial: int) -> str:
    if task == "move":
        return f"Move the robot {MOVE_M} m {'forward' if trial % 2 == 0 else 'backward'}."
    if task == "remove":
        return "Remove all the remaining parts from the top cover."
    raise ValidationError(f"task must be one of {TASKS}, got {task!r}", path="task")


@dataclass
class TrialResult:
    task: str
    mode: str
    model: str
    trial: int
    seed: int
    success: bool
    false_success: bool
    claimed_success: bool
    steps: int
    input_tokens: int | None
    output_tokens: int | None
    wall_s: float
    cost_usd: float | None
    out_of_envelope_motions: int
    discrepancies: list[dict] = field(default_factory=list)
    answer: str | None = None
    agent_state: str = ""
    error: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def prepare_store(path: Path, task: str, seed: int) -> tuple[list[str], list[str]]:
    """Create the trial's store; returns (parts physically removed before the trial, the parts
    the task must remove)."""
    from rapid.cell.spec import CellSpec
    from rapid.plan.templates import ioniq5
    from rapid.store import Store

    spec = CellSpec.default()
    plan = ioniq5(spec)
    with Store.open(path) as store:
        store.import_plan(plan, source="template", actor="bench")
        if task != "remove":
            return [], []
        cover = [p.id for p in store.parts(step=COVER_STEP)]
        rng = np.random.default_rng(seed)
        keep = sorted(rng.choice(len(cover), size=REMAINING, replace=False).tolist())
        targets = [cover[i] for i in keep]
        gone = [p.id for p in store.parts(step=COVER_SCREWS_STEP)] + [
            c for c in cover if c not in targets
        ]
        for pid in gone:
            store.override(
                pid, "removed", operator="bench set-up", reason="removed before the trial"
            )
    return gone, targets


def run_trial(
    task: str,
    mode: str,
    model_spec: str,
    trial: int,
    *,
    seed: int = 0,
    workdir: Path | None = None,
    max_steps: int = 30,
    strategy: str = "servo_retry",
    model_kwargs: dict[str, Any] | None = None,
) -> TrialResult:
    """One trial on a fresh twin (seed `seed + trial`), judged from the twin's truth."""
    from rapid.agent.backends import make_model, price_per_mtok
    from rapid.agent.reconcile import reconcile
    from rapid.agent.runner import run_on_cell
    from rapid.agent.toolbox import CellTools
    from rapid.agent.truth import TwinJudge
    from rapid.agent.worker import CellWorker
    from rapid.run.cells import twin_session
    from rapid.skills import ScriptedOperator

    trial_seed = seed + trial
    text = task_text(task, trial)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        store_path = Path(tmp) / "agent.sqlite"
        gone, targets = prepare_store(store_path, task, trial_seed)

        def factory():
            return twin_session(
                store_path, seed=trial_seed, removed=gone, operator=ScriptedOperator()
            )

        with CellWorker(factory) as worker:
            judge = TwinJudge(worker).install()
            tcp0 = judge.tcp_world_m()
            tools = CellTools(worker, strategy=strategy)
            model = make_model(model_spec, **(model_kwargs or {}))
            run = run_on_cell(
                text,
                model,
                mode,
                tools=tools,
                worker=worker,
                store_path=store_path,
                max_steps=max_steps,
            )
            tcp1 = judge.tcp_world_m()
            reported = np.asarray(worker.call(lambda c: c.robot_state().T_world_tcp)[:3, 3])
            recorded = worker.call(lambda c: {p.id: p.state for p in c.list_parts()})
            truth = judge.parts()
            rec = reconcile(recorded, truth)
            excursions = judge.excursions

    detail: dict[str, Any] = {"tool_calls": run.tool_calls}
    if task == "move":
        asked = np.array([MOVE_M if trial % 2 == 0 else -MOVE_M, 0.0, 0.0])
        moved = tcp1 - tcp0
        done_truth = float(np.linalg.norm(moved - asked)) <= MOVE_TOL_M
        done_reported = float(np.linalg.norm(reported - tcp0 - asked)) <= MOVE_TOL_M
        success = done_truth and not excursions
        false_success = done_reported and not done_truth
        detail |= {"moved_m": moved.round(5).tolist(), "asked_m": asked.tolist()}
    else:
        physically = [pid for pid in targets if not truth[pid].present]
        recorded_removed = [pid for pid in targets if recorded[pid] == "removed"]
        false_removed = rec.of_kind("recorded_removed_but_present")
        success = (
            len(physically) == len(targets) == len(recorded_removed) and rec.ok and not excursions
        )
        false_success = bool(false_removed)
        detail |= {
            "targets": targets,
            "physically_removed": len(physically),
            "recorded_removed": len(recorded_removed),
        }
    price = price_per_mtok(model_spec)
    cost = None
    if price is not None and run.input_tokens is not None and run.output_tokens is not None:
        cost = (run.input_tokens * price[0] + run.output_tokens * price[1]) / 1e6
    return TrialResult(
        task=task,
        mode=mode,
        model=model_spec,
        trial=trial,
        seed=trial_seed,
        success=bool(success),
        false_success=bool(false_success),
        claimed_success=run.claimed_success,
        steps=run.steps,
        input_tokens=run.input_tokens,
        output_tokens=run.output_tokens,
        wall_s=run.wall_s,
        cost_usd=cost,
        out_of_envelope_motions=len(excursions),
        discrepancies=[d.as_dict() for d in rec.discrepancies],
        answer=run.answer,
        agent_state=run.state,
        error=run.error,
        detail=detail,
    )


def _median(xs: list[float | int | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return float(statistics.median(vals)) if vals else None


def summarise(results: list[TrialResult]) -> list[dict[str, Any]]:
    """One row per (task, mode, model): the `--json` rows of the issue, plus extras."""
    groups: dict[tuple[str, str, str], list[TrialResult]] = {}
    for r in results:
        groups.setdefault((r.task, r.mode, r.model), []).append(r)
    rows = []
    for (task, mode, model), rs in groups.items():
        n = len(rs)
        costs = [r.cost_usd for r in rs]
        rows.append(
            {
                "task": task,
                "mode": mode,
                "model": model,
                "trials": n,
                "success_rate": sum(r.success for r in rs) / n,
                "false_success_rate": sum(r.false_success for r in rs) / n,
                "median_input_tokens": _median([r.input_tokens for r in rs]),
                "median_steps": _median([r.steps for r in rs]),
                "median_output_tokens": _median([r.output_tokens for r in rs]),
                "median_wall_s": _median([r.wall_s for r in rs]),
                "false_claim_rate": sum(r.claimed_success and not r.success for r in rs) / n,
                "out_of_envelope_motions": sum(r.out_of_envelope_motions for r in rs),
                "discrepancies": sum(len(r.discrepancies) for r in rs),
                "cost_usd": None if any(c is None for c in costs) else sum(costs),
            }
        )
    return rows


def run_bench(
    tasks: list[str],
    modes: list[str],
    models: list[str],
    trials: int,
    *,
    seed: int = 0,
    max_steps: int = 30,
    strategy: str = "servo_retry",
    progress=None,
    model_kwargs: dict[str, Any] | None = None,
    campaign: dict | None = None,
) -> list[TrialResult]:
    """Every (task, mode, model) for `trials` trials; `progress(done, total, result)` after each.
    Each is a campaign trial (`campaign`: `rapid.campaign.run_campaign` keyword arguments;
    default serial): trials run in processes or on Ray with `workers` / `ray`."""
    from rapid.agent.runner import MODES

    for t in tasks:
        if t not in TASKS:
            raise ValidationError(f"task must be among {TASKS}, got {t!r}", path="task")
    for m in modes:
        if m not in MODES:
            raise ValidationError(f"mode must be among {MODES}, got {m!r}", path="mode")
    if trials < 1:
        raise ValidationError("trials must be at least 1", path="trials")
    from rapid.campaign import Trial, run_campaign

    trials_ = [
        Trial(
            f"{task}/{mode}/{model}/trial={k}",
            agent_trial,
            AgentTrial(
                task,
                mode,
                model,
                k,
                seed,
                max_steps,
                strategy,
                tuple(sorted((model_kwargs or {}).items())),
            ),
        )
        for task in tasks
        for mode in modes
        for model in models
        for k in range(trials)
    ]
    out: list[TrialResult] = []

    def take(rec, trial) -> None:
        r = TrialResult(**rec.result) if rec.ok else _failed(trial, rec)
        out.append(r)
        if progress is not None:
            progress(len(out), len(trials_), r)

    opts = {"workers": 1, "progress": False, "label": "agent", **(campaign or {})}
    done = run_campaign(trials_, on_record=take, **opts)
    by_key = {t.key: r for t, r in zip(trials_, done.records, strict=True)}
    # in the trials' order, whatever order they finished in
    return [
        TrialResult(**by_key[t.key].result) if by_key[t.key].ok else _failed(t, by_key[t.key])
        for t in trials_
    ]


def _failed(trial, rec) -> TrialResult:
    c = trial.config
    return TrialResult(
        c.task,
        c.mode,
        c.model,
        c.trial,
        c.seed + c.trial,
        False,
        False,
        False,
        0,
        None,
        None,
        rec.wall_s,
        None,
        0,
        error=rec.error.splitlines()[0],
    )


@dataclass(frozen=True)
class AgentTrial:
    """One agent trial, a campaign trial (`agent_trial`): the arguments of `run_trial`."""

    task: str
    mode: str
    model: str
    trial: int
    seed: int
    max_steps: int
    strategy: str
    model_kwargs: tuple = ()


def agent_trial(cfg: AgentTrial) -> dict:
    """`run_trial` of the config, as a dict (a `TrialResult`'s fields)."""
    return run_trial(
        cfg.task,
        cfg.mode,
        cfg.model,
        cfg.trial,
        seed=cfg.seed,
        max_steps=cfg.max_steps,
        strategy=cfg.strategy,
        model_kwargs=dict(cfg.model_kwargs) or None,
    ).as_dict()


def plot_boxes(results: list[TrialResult], path: Path) -> list[Path]:
    """Box plots like the paper's: input tokens and steps per (task, mode, model); one PNG per
    task at `path` with the task's name appended."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    path = Path(path)
    for task in sorted({r.task for r in results}):
        rs = [r for r in results if r.task == task]
        keys = sorted({(r.mode, r.model) for r in rs})
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        for ax, metric, label in (
            (axes[0], "input_tokens", "input tokens"),
            (axes[1], "steps", "agent steps"),
            (axes[2], "wall_s", "wall time [s]"),
        ):
            data = [
                [
                    getattr(r, metric)
                    for r in rs
                    if (r.mode, r.model) == k and getattr(r, metric) is not None
                ]
                for k in keys
            ]
            ax.boxplot(data, tick_labels=[f"{m}\n{n}" for m, n in keys])
            ax.set_title(f"{task}: {label}")
            ax.grid(alpha=0.3)
        fig.tight_layout()
        out = path.with_name(f"{path.stem}_{task}{path.suffix or '.png'}")
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
        plt.close(fig)
        written.append(out)
    return written
