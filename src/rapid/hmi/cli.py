"""`rapid console`: the operator's web console over a store (view only; `rapid demo --console`
attaches it to a running job, with operator requests, confirmations and pause / resume / stop;
`rapid console --agent` puts the store's plan on a twin cell and adds the chat with the agent).
`rapid confirm`: an operator confirms (or withdraws) a hazardous step from the terminal."""

from __future__ import annotations

import argparse

__all__ = ["register", "register_bench", "DEFAULT_CONSOLE_PORT"]

DEFAULT_CONSOLE_PORT = 8765


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("console", help="serve the operator's web console for a store (view only)")
    p.add_argument("--store", default="out/demo/rapid.sqlite",
                   help="the store to show (default: out/demo/rapid.sqlite)")  # fmt: skip
    p.add_argument("--plan", default=None, help="plan id (default: the store's only plan)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; any other address needs an "
                   "operator token)")  # fmt: skip
    p.add_argument("--port", type=int, default=DEFAULT_CONSOLE_PORT,
                   help=f"port (default {DEFAULT_CONSOLE_PORT}; 0: any free port)")  # fmt: skip
    p.add_argument("--token-file", default=None,
                   help="file holding the operator token (or RAPID_OPERATOR_TOKEN); required "
                   "when --host is not a loopback address")  # fmt: skip
    p.add_argument("--agent", action="store_true",
                   help="build a twin cell on the store (seed --seed) and chat with the agent "
                   "(tool mode) in the console")  # fmt: skip
    p.add_argument("--model", default=None,
                   help="the agent's model with --agent (default: $RAPID_AGENT_MODEL or "
                   "scripted; see rapid agent --help)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="twin pack seed with --agent (default 0)")
    p.set_defaults(handler=_console)

    c = sub.add_parser(
        "confirm",
        help="as the operator, confirm a hazardous step (the robot acts on it only after that)",
    )
    c.add_argument(
        "--store",
        default="out/demo/rapid.sqlite",
        help="the job's store (default: out/demo/rapid.sqlite)",
    )
    c.add_argument("--plan", default=None, help="plan id (default: the store's only plan)")
    c.add_argument("--step", default=None, help="the step to confirm, e.g. s04")
    c.add_argument("--operator", default=None, help="your name (recorded with the time)")
    c.add_argument("--withdraw", action="store_true", help="withdraw the step's confirmation")
    c.add_argument("--list", action="store_true", help="list the hazardous steps and who confirmed")
    c.set_defaults(handler=_confirm)


def _console(args: argparse.Namespace) -> int:
    import sys

    from rapid.errors import ConfigError
    from rapid.guard import operator_token
    from rapid.hmi.server import ConsoleServer

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be in [0, 65535], got {args.port}")
    token = operator_token(args.token_file)
    if args.agent:
        return _console_with_agent(args, token)
    try:
        server = ConsoleServer(
            args.store, plan_id=args.plan, host=args.host, port=args.port, token=token
        )
    except OSError as exc:
        raise ConfigError(f"cannot listen on {args.host}:{args.port}: {exc}") from None
    hint = " (open it with ?token=<the operator token>)" if token else ""
    print(f"RAPID console (view only) for {args.store}: {server.url}{hint}  (Ctrl-C to quit)",
          file=sys.stderr, flush=True)  # fmt: skip
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


def _console_with_agent(args: argparse.Namespace, token: str | None) -> int:
    """The console over a twin cell on the store, with the agent's chat."""
    import sys
    from pathlib import Path

    from rapid.agent.worker import CellWorker
    from rapid.errors import ConfigError
    from rapid.guard import check_bind
    from rapid.hmi.chat import worker_chat
    from rapid.hmi.operator import WebOperator
    from rapid.hmi.server import ConsoleServer
    from rapid.run.cells import twin_session
    from rapid.skills.views import removed_part_ids

    check_bind(args.host, token, what="the console")  # before the cell is built
    store = Path(args.store)
    removed = removed_part_ids(store) if store.exists() else []
    operator = WebOperator()

    def factory():
        return twin_session(store, seed=args.seed, removed=removed, operator=operator)

    with CellWorker(factory) as worker:
        session = worker.call(lambda s: s)
        operator.control = session.control
        chat = worker_chat(worker, args.model)
        try:
            server = ConsoleServer(store, plan_id=args.plan, operator=operator,
                                   control=session.control, safety=session.safety, chat=chat,
                                   spec=session.spec, host=args.host, port=args.port,
                                   token=token)  # fmt: skip
        except OSError as exc:
            raise ConfigError(f"cannot listen on {args.host}:{args.port}: {exc}") from None
        print(f"RAPID console with the agent ({chat.model_name}) on a twin of {store}: "
              f"{server.url}  (Ctrl-C to quit)", file=sys.stderr, flush=True)  # fmt: skip
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            server.close()
    return 0


def _confirm(args: argparse.Namespace) -> int:
    import time

    from rapid.errors import ConfigError
    from rapid.skills.safety import open_policy

    with open_policy(args.store, args.plan) as policy:
        if args.list:
            for st in policy.steps():
                if not st.hazards:
                    continue
                conf = policy.confirmation(st.id)
                when = (
                    ""
                    if conf is None
                    else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(conf.confirmed_at))
                )
                who = "not confirmed" if conf is None else f"confirmed by {conf.operator} {when}"
                hazards = ", ".join(h.value for h in st.hazards)
                print(f"{st.id}  {st.actor.value:5}  {hazards:30}  {who}")
            return 0
        if args.step is None or args.operator is None:
            raise ConfigError("give --step and --operator (or --list)")
        if args.withdraw:
            policy.decline(args.step, args.operator)
            print(f"step {args.step}: confirmation withdrawn by {args.operator.strip()}")
            return 0
        conf = policy.confirm(args.step, args.operator)
        print(f"step {conf.step_id} ({', '.join(conf.hazards)}) confirmed by {conf.operator}")
    return 0


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    b = bench_sub.add_parser(
        "console",
        help="concurrent clients on the console of a running demo (p50 / p99 per round)",
        description="Starts `rapid demo --console` in its own process and measures rounds of N "
        "concurrent clients (127.0.0.1), each GETting the console's main JSON views, while the "
        "demo's run is running; the operator's requests are answered between rounds.",
    )
    b.add_argument("--clients", type=int, default=200, help="concurrent clients (default 200)")
    b.add_argument("--rounds", type=int, default=5, help="rounds while the demo runs (default 5)")
    b.add_argument("--max-parts", type=int, default=2, help="the demo's --max-parts (default 2)")
    b.add_argument("--seed", type=int, default=0, help="twin pack seed (default 0)")
    b.add_argument("--p99-limit-s", type=float, default=1.0,
                   help="exit 1 when a round's p99 exceeds this [s] (default 1)")  # fmt: skip
    b.add_argument("--json", metavar="PATH", help="write the rounds as JSON")
    b.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    from rapid.errors import ConfigError
    from rapid.hmi.bench import main

    if args.clients < 1 or args.rounds < 1 or args.max_parts < 1:
        raise ConfigError("--clients, --rounds and --max-parts must be at least 1")
    return main(args)
