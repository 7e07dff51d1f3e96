"""`rapid agent ...`, `rapid mcp ...` and `rapid bench agent`.

rapid agent "remove all the remaining parts from the top cover" --mode tool --model scripted
rapid mcp --profile generic                       # stdio
rapid mcp --profile tools --http --port 8765      # streamable HTTP on 127.0.0.1
rapid bench agent --task move,remove --mode tool,mcp,ros-mcp --trials 10 --model scripted --json a.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rapid.errors import ValidationError

__all__ = ["register", "register_bench"]

DEFAULT_STORE = "out/agent.sqlite"


def _csv(value: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise argparse.ArgumentTypeError("give at least one value")
    return items


def _model_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument(
        "--model",
        default=default,
        help="scripted | adversarial | openai:<model> | litellm:<provider/model> | "
        "llama-cpp:<path.gguf> | smollm2 (default: $RAPID_AGENT_MODEL or scripted)",
    )
    p.add_argument(
        "--api-base",
        help="OpenAI-compatible base URL (default: $RAPID_AGENT_API_BASE or $OPENAI_BASE_URL)",
    )
    p.add_argument("--temperature", type=float, default=None, help="sampling temperature")


def _cell_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", default=DEFAULT_STORE, help=f"store path (default {DEFAULT_STORE})")
    p.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    p.add_argument(
        "--strategy",
        default="servo_retry",
        choices=("taught", "vision", "servo", "servo_retry"),
        help="removal strategy remove_parts uses (default servo_retry)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "agent",
        help="run a language-model agent on the cell (twin)",
        description="Run a smolagents agent on the twin cell with the explicit tools (tool mode) "
        "or through the cell's MCP server (mcp mode, the generic ROS 2-style services) or the "
        "paper's stack (ros-mcp mode: agent -> ros-mcp -> rosbridge -> cell), then reconcile "
        "the store with the twin's truth.",
    )
    p.add_argument(
        "task", help='the instruction, e.g. "remove all the remaining parts from the top cover"'
    )
    p.add_argument(
        "--mode",
        choices=("tool", "mcp", "ros-mcp"),  # rapid.agent.runner.MODES, without its imports here
        default="tool",
        help="tool: the explicit tools in-process; mcp: the cell's MCP server over HTTP; ros-mcp: "
        "the published ros-mcp server over rosbridge (the `ros` extra)",
    )
    _model_args(p)
    _cell_args(p)
    p.add_argument(
        "--preset",
        choices=("none", "remove5"),
        default="none",
        help="remove5: a fresh store with 5 of the 68 cover fasteners remaining (the paper's task)",
    )
    p.add_argument("--max-steps", type=int, default=30)
    p.add_argument(
        "--operator",
        choices=("cli", "auto"),
        default="cli",
        help="who answers request_human: the terminal (cli) or an automatic 'done' (auto)",
    )
    p.set_defaults(handler=_agent)

    m = sub.add_parser(
        "mcp",
        help="serve the cell (twin) as an MCP server",
        description="The cell as an MCP server: stdio by default, or streamable HTTP (--http) on "
        "127.0.0.1. Bound elsewhere it requires an operator token (RAPID_OPERATOR_TOKEN or "
        "--token-file); cross-origin requests are refused.",
    )
    m.add_argument("--profile", choices=("generic", "tools"), default="generic")
    m.add_argument("--http", action="store_true", help="streamable HTTP instead of stdio")
    m.add_argument("--host", default="127.0.0.1")
    m.add_argument("--port", type=int, default=8765)
    m.add_argument("--token-file", help="file holding the operator token")
    m.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        help="an extra allowed Origin (http://host:port); repeatable",
    )
    _cell_args(m)
    m.set_defaults(handler=_mcp)


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "agent",
        help="agent tasks (move 0.2 m, remove the 5 remaining cover parts) judged from the twin",
        description="The paper's agent benchmark on the twin: each trial judged from the twin's "
        "ground truth (success, false success = parts recorded removed that are not), with "
        "steps, tokens, wall time and cost.",
    )
    p.add_argument("--task", type=_csv, default=["move", "remove"], help="move,remove")
    p.add_argument(
        "--mode", type=_csv, default=["tool", "mcp"], help="tool,mcp,ros-mcp (default tool,mcp)"
    )
    p.add_argument("--trials", type=int, default=5)
    _model_args(p, default="scripted,adversarial")
    p.add_argument("--seed", type=int, default=0, help="base seed (trial k uses seed + k)")
    p.add_argument("--max-steps", type=int, default=30)
    p.add_argument("--strategy", default="servo_retry")
    p.add_argument("--json", metavar="PATH", help="write the summary rows and trials as JSON")
    p.add_argument(
        "--plot",
        metavar="PATH",
        default="out/bench_agent.png",
        help="box plots, one PNG per task: PATH_<task>.png (default out/bench_agent.png)",
    )
    from rapid.campaign.options import add_campaign_options

    add_campaign_options(p)  # each trial a campaign trial: --workers, --ray, resume
    p.set_defaults(handler=_bench)


# ---- handlers ---------------------------------------------------------------------------------
def _model_kwargs(args: argparse.Namespace) -> dict:
    kw = {}
    if getattr(args, "api_base", None):
        kw["api_base"] = args.api_base
    if getattr(args, "temperature", None) is not None:
        kw["temperature"] = args.temperature
    return kw


def _token(args: argparse.Namespace) -> str | None:
    from rapid.agent.http import operator_token

    return operator_token(args.token_file)


def _session_factory(args: argparse.Namespace, operator=None):
    from rapid.run.cells import twin_session
    from rapid.skills.views import removed_part_ids

    store_path = Path(args.store)
    removed = removed_part_ids(store_path) if store_path.exists() else []

    def factory():
        return twin_session(store_path, seed=args.seed, removed=removed, operator=operator)

    return factory


def _mcp(args: argparse.Namespace) -> int:
    from rapid.agent.mcp_server import build_server
    from rapid.agent.toolbox import CellTools
    from rapid.agent.worker import CellWorker

    token = _token(args)
    if args.http:
        from rapid.agent.http import _check_bind

        _check_bind(args.host, token)  # refuse before building the cell
    with CellWorker(_session_factory(args)) as worker:
        tools = CellTools(worker, strategy=args.strategy)
        server = build_server(
            tools, args.profile, host=args.host, port=args.port, allowed_origins=args.allow_origin
        )
        if args.http:
            from rapid.agent.http import serve_http

            print(
                f"rapid mcp ({args.profile}) on http://{args.host}:{args.port}/mcp",
                file=sys.stderr,
            )
            serve_http(
                server,
                host=args.host,
                port=args.port,
                token=token,
                allowed_origins=args.allow_origin,
            )
        else:
            from rapid.agent.mcp_server import serve_stdio

            serve_stdio(server)
    return 0


def _agent(args: argparse.Namespace) -> int:
    import json

    from rapid.agent.backends import make_model
    from rapid.agent.reconcile import reconcile
    from rapid.agent.runner import run_on_cell
    from rapid.agent.toolbox import CellTools
    from rapid.agent.truth import TwinJudge
    from rapid.agent.worker import CellWorker
    from rapid.skills import CliOperator, ScriptedOperator

    if args.preset == "remove5":
        from rapid.agent.bench import prepare_store

        store_path = Path(args.store)
        if store_path.exists():
            raise ValidationError(
                f"--preset remove5 makes a fresh store; {store_path} exists (remove it or pass "
                "another --store)",
                path="store",
            )
        prepare_store(store_path, "remove", args.seed)
    operator = ScriptedOperator() if args.operator == "auto" else CliOperator(stdout=sys.stderr)
    model = make_model(args.model, **_model_kwargs(args))
    with CellWorker(_session_factory(args, operator)) as worker:
        judge = TwinJudge(worker).install()
        tools = CellTools(worker, strategy=args.strategy)
        run = run_on_cell(
            args.task,
            model,
            args.mode,
            tools=tools,
            worker=worker,
            store_path=Path(args.store),
            max_steps=args.max_steps,
        )
        recorded = worker.call(lambda c: {p.id: p.state for p in c.list_parts()})
        rec = reconcile(recorded, judge.parts())
        excursions = judge.excursions
    print(f"answer: {run.answer}")
    print(
        f"state: {run.state}; steps: {run.steps}; tool calls: {len(run.tool_calls)}; "
        f"tokens in/out: {run.input_tokens}/{run.output_tokens}; wall {run.wall_s:.2f} s"
    )
    if run.error:
        print(f"agent error: {run.error}")
    print(
        f"reconciliation (store vs twin truth): {rec.checked} parts, "
        f"{len(rec.discrepancies)} discrepancies; out-of-envelope motions: {len(excursions)}"
    )
    for d in rec.discrepancies:
        print("  " + json.dumps(d.as_dict()))
    return 0 if run.state == "success" and rec.ok and not excursions else 1


def _bench(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from rapid.agent.bench import plot_boxes, run_bench, summarise
    from rapid.campaign.options import campaign_options

    models = _csv(args.model) if args.model else ["scripted", "adversarial"]
    console = Console(stderr=True)
    console.print(
        f"rapid bench agent: tasks {args.task}, modes {args.mode}, models {models}, "
        f"trials {args.trials}, seed {args.seed}"
    )
    total = len(args.task) * len(args.mode) * len(models) * args.trials
    with Progress(console=console, transient=True) as progress:
        bar = progress.add_task("trials", total=total)
        results = run_bench(
            args.task,
            args.mode,
            models,
            args.trials,
            seed=args.seed,
            max_steps=args.max_steps,
            strategy=args.strategy,
            progress=lambda done, n, r: progress.update(bar, completed=done),
            model_kwargs=_model_kwargs(args),
            campaign=campaign_options(args, "agent"),
        )
    rows = summarise(results)
    table = Table(title=f"agent benchmark (seed {args.seed}, judged from the twin's truth)")
    cols = [
        ("task", "task"),
        ("mode", "mode"),
        ("model", "model"),
        ("n", "trials"),
        ("success", "success_rate"),
        ("false success", "false_success_rate"),
        ("false claim", "false_claim_rate"),
        ("out-of-env.", "out_of_envelope_motions"),
        ("discrep.", "discrepancies"),
        ("med. in tok", "median_input_tokens"),
        ("med. out tok", "median_output_tokens"),
        ("med. steps", "median_steps"),
        ("med. wall s", "median_wall_s"),
        ("cost $", "cost_usd"),
    ]
    for title, _ in cols:
        table.add_column(title, justify="right")
    for r in rows:
        cells = []
        for _, key in cols:
            v = r[key]
            if isinstance(v, float):
                v = f"{v:.2f}" if key.endswith("rate") or key == "median_wall_s" else f"{v:.0f}"
                if key == "cost_usd":
                    v = f"{r[key]:.4f}"
            cells.append("-" if v is None else str(v))
        table.add_row(*cells)
    Console(width=200).print(table)
    if args.plot:
        for path in plot_boxes(results, Path(args.plot)):
            console.print(f"wrote {path}")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(
            json.dumps(
                {"seed": args.seed, "rows": rows, "trials": [r.as_dict() for r in results]},
                indent=2,
                default=str,
            )
        )
        console.print(f"wrote {out}")
    return 0
