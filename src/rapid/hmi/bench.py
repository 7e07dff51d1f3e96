"""`rapid bench console`: N concurrent clients on the console of a running demo.

The demo runs as its own process (`rapid demo --console PORT --max-parts M`, the real job on a
fresh twin), as it does for an operator; this process is the clients: each round, `clients`
connections open at once on 127.0.0.1 and each GETs the main JSON views (`rapid.hmi.load`).
Between rounds the operator's requests the demo waits on are answered `done` through the API, so
the robot keeps working while it is measured. A round counts only while the demo's run is
`running` (its status read from the console itself). Prints a table, writes `--json`.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rapid.errors import RapidError
from rapid.hmi.load import MAIN_VIEWS, LoadResult, hammer

__all__ = ["ConsoleBench", "run_console_bench"]


@dataclass
class ConsoleBench:
    clients: int
    rounds: list[dict[str, Any]] = field(default_factory=list)
    demo_rc: int | None = None
    answered_requests: int = 0
    machine: dict[str, Any] = field(default_factory=dict)

    @property
    def worst_p99_s(self) -> float:
        return max((r["p99_s"] for r in self.rounds), default=float("inf"))

    @property
    def all_answered(self) -> bool:
        return all(r["failed"] == 0 for r in self.rounds) and bool(self.rounds)

    def as_dict(self) -> dict[str, Any]:
        return {
            "clients": self.clients,
            "views": list(MAIN_VIEWS),
            "rounds": self.rounds,
            "worst_p99_s": self.worst_p99_s,
            "all_answered": self.all_answered,
            "demo_rc": self.demo_rc,
            "operator_requests_answered": self.answered_requests,
            "machine": self.machine,
        }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(port: int, path: str) -> Any:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=10) as r:
        return json.loads(r.read())


def _post(port: int, path: str, body: dict) -> None:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}{path}",
        data=json.dumps(body).encode(),
        method="POST",
        headers={"Content-Type": "application/json"},
    )
    # refused: answered meanwhile, or the run stopped; nothing to do
    with contextlib.suppress(urllib.error.HTTPError):
        urllib.request.urlopen(req, timeout=10).close()


def _answer_requests(port: int) -> int:
    pending = _get(port, "/api/requests")["pending"]
    for req in pending:
        _post(port, f"/api/requests/{req['id']}", {"answer": "done", "operator": "bench"})
    return len(pending)


def run_console_bench(
    *,
    clients: int = 200,
    rounds: int = 5,
    max_parts: int = 2,
    seed: int = 0,
    timeout_s: float = 30.0,
    startup_s: float = 120.0,
    progress=None,
) -> ConsoleBench:
    """Start the demo with its console, measure `rounds` rounds of `clients` clients while its
    run is `running`, then let it finish."""
    bench = ConsoleBench(clients)
    bench.machine = {"cpus": os.cpu_count(), "load_1min": round(os.getloadavg()[0], 2)}
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="rapid-bench-console-") as tmp:
        out = Path(tmp) / "demo"
        proc = subprocess.Popen(
            [sys.executable, "-m", "rapid.cli", "demo", "--out", str(out), "--seed", str(seed),
             "--max-parts", str(max_parts), "--no-progress", "--console", str(port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
        )  # fmt: skip
        try:
            t0 = time.monotonic()
            while True:  # the console answers once the job has built its cell
                if proc.poll() is not None:
                    raise RapidError(
                        f"the demo ended before its console answered: {proc.stderr.read()[-2000:]}"
                    )
                try:
                    status = _get(port, "/api/status")
                    if status["run"] is not None:
                        break
                except OSError:
                    pass
                if time.monotonic() - t0 > startup_s:
                    raise RapidError(f"the demo's console did not answer within {startup_s:.0f} s")
                time.sleep(0.2)
            while len(bench.rounds) < rounds and proc.poll() is None:
                try:
                    run = _get(port, "/api/status")["run"]
                except OSError:  # the job ended and its console with it
                    break
                if run is None or run["status"] != "running":
                    break
                result: LoadResult = hammer(port, clients=clients, timeout_s=timeout_s)
                row = {"round": len(bench.rounds) + 1, "run_status": run["status"],
                       **result.as_dict()}  # fmt: skip
                bench.rounds.append(row)
                if progress is not None:
                    progress(row)
                with contextlib.suppress(OSError):  # the job ended, and its console with it
                    bench.answered_requests += _answer_requests(port)
            while proc.poll() is None:  # let it finish: answer what it asks
                with contextlib.suppress(OSError):  # the job ended, and its console with it
                    bench.answered_requests += _answer_requests(port)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=0.5)
            bench.demo_rc = proc.returncode
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=20)
    return bench


def main(args) -> int:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    con.print(
        f"rapid bench console: {args.clients} concurrent clients x {len(MAIN_VIEWS)} GETs per "
        f"round, {args.rounds} rounds, while `rapid demo --max-parts {args.max_parts} --seed "
        f"{args.seed}` runs (its console on 127.0.0.1)"
    )
    bench = run_console_bench(
        clients=args.clients,
        rounds=args.rounds,
        max_parts=args.max_parts,
        seed=args.seed,
        progress=lambda r: con.print(
            f"  round {r['round']}: p99 {r['p99_s']:.3f} s, {r['answered']}/{r['requests']} answered"
        ),
    )
    table = Table(title=f"console under load ({args.clients} clients, 127.0.0.1)")
    for col in (
        "round",
        "run",
        "requests",
        "answered",
        "failed",
        "p50 s",
        "p99 s",
        "max s",
        "wall s",
    ):
        table.add_column(col, justify="right")
    for r in bench.rounds:
        table.add_row(str(r["round"]), r["run_status"], str(r["requests"]), str(r["answered"]),
                      str(r["failed"]), f"{r['p50_s']:.3f}", f"{r['p99_s']:.3f}",
                      f"{r['max_s']:.3f}", f"{r['wall_s']:.2f}")  # fmt: skip
    con.print(table)
    con.print(
        f"worst p99 {bench.worst_p99_s:.3f} s; all answered: {bench.all_answered}; demo exit "
        f"{bench.demo_rc}; operator requests answered: {bench.answered_requests}; machine "
        f"{bench.machine}"
    )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(bench.as_dict(), indent=2))
        con.print(f"wrote {args.json}")
    return 0 if bench.all_answered and bench.worst_p99_s <= args.p99_limit_s else 1
