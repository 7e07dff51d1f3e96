"""The campaign runner: many independent trials, serial, in local processes or on Ray.

A trial is a module-level function of one picklable config (`Trial.fn(Trial.config) -> dict`),
pure in its config and seed: no globals, no wall clock in its result. The runner therefore
returns the same results whatever runs them, and in the trials' order, whatever order they finish
in. Each finished trial is appended at once to a JSON-lines results file (one line per trial,
fsynced); a campaign started again on the same file skips the trials it holds (a killed campaign
resumes where it stopped) and refuses a file whose trial of the same key had another config.

Backends: `workers=1` runs in this process; `workers=N` in N spawned processes
(`ProcessPoolExecutor`; spawned, not forked, so a worker never inherits a renderer's GL context);
`ray=""` on a local Ray started for the campaign, `ray="host:port"` or `"auto"` on a running Ray
cluster (`pip install 'rapid-disassembly[cluster]'`; Ray is imported only then).

A trial that raises is recorded as failed with its error (the campaign goes on); failures count
as finished on resume, since the same config fails the same way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rapid.errors import ValidationError

__all__ = [
    "Trial",
    "TrialRecord",
    "CampaignResult",
    "Backend",
    "run_campaign",
    "config_digest",
    "trials_digest",
    "read_records",
    "default_workers",
]

Backend = str
"""`"serial"`, `"processes"` or `"ray"` (`CampaignResult.backend`)."""

# Worker processes run one trial each per core: numeric libraries and the software renderer must
# not spawn their own thread pools on top (N workers x N BLAS / llvmpipe threads thrash a small
# machine; 4 removal trials on 2 workers: 150 s with Mesa's default threads, 110 s with one).
_SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
    "LP_NUM_THREADS": "1",  # Mesa llvmpipe, the off-screen renderer without a GPU
    # ONNX Runtime's own pool (the detector) ignores the variables above; its idle threads spin
    "RAPID_INFERENCE_THREADS": "1",
}


@dataclass(frozen=True)
class Trial:
    """One unit of a campaign. key: unique and stable (it names the trial in the results file,
    e.g. `"servo_retry/seed=3"`); fn: a module-level function (pickled by reference);
    config: its one argument, picklable (a frozen dataclass of plain values)."""

    key: str
    fn: Callable[[Any], dict]
    config: Any


@dataclass(frozen=True)
class TrialRecord:
    """A finished trial: result (None when it failed), error (the traceback's last line and the
    traceback, None when it succeeded), wall_s (what it took where it ran; not part of the
    result, so results stay comparable across backends)."""

    key: str
    config_digest: str
    result: dict | None
    error: str | None = None
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_line(self) -> str:
        return json.dumps(
            {
                "key": self.key,
                "config": self.config_digest,
                "ok": self.ok,
                "result": self.result,
                "error": self.error,
                "wall_s": round(self.wall_s, 3),
            },
            sort_keys=True,
        )

    def result_line(self) -> str:
        """The canonical bytes of the result (what must agree across backends)."""
        return json.dumps({"key": self.key, "result": self.result}, sort_keys=True)


@dataclass
class CampaignResult:
    """records: one per trial, in the trials' order; executed: keys run by this call (the
    others came from the results file); backend; wall_s: this call's wall time."""

    records: list[TrialRecord]
    executed: list[str]
    backend: Backend
    workers: int
    wall_s: float
    results_path: Path | None = None
    failures: list[TrialRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.failures = [r for r in self.records if not r.ok]

    @property
    def results(self) -> list[dict]:
        """The successful trials' results, in the trials' order."""
        return [r.result for r in self.records if r.ok and r.result is not None]

    def by_key(self) -> dict[str, TrialRecord]:
        return {r.key: r for r in self.records}


def default_workers() -> int:
    """The machine's cores (as many as this process may use)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _canonical(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {
            "__type__": type(obj).__qualname__,
            **{f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)},
        }
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, list | tuple):
        return [_canonical(v) for v in obj]
    if isinstance(obj, float | int | str | bool) or obj is None:
        return obj
    dump = getattr(type(obj), "model_dump", None)  # a pydantic model's own serialisation
    if dump is not None:
        return {"__type__": type(obj).__qualname__, **_canonical(obj.model_dump(mode="json"))}
    return repr(obj)


def config_digest(fn: Callable, config: Any) -> str:
    """A stable digest of (function, config): the same trial always hashes the same."""
    blob = json.dumps(
        {"fn": f"{fn.__module__}.{fn.__qualname__}", "config": _canonical(config)},
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def trials_digest(trials: Sequence[Trial]) -> str:
    """A digest of the trials' keys and configs (names a campaign's default results file)."""
    h = hashlib.sha256()
    for t in trials:
        h.update(t.key.encode())
        h.update(config_digest(t.fn, t.config).encode())
    return h.hexdigest()[:12]


def read_records(path: str | Path) -> dict[str, TrialRecord]:
    """The finished trials in a results file, by key. A torn last line (the campaign was killed
    while writing it) is ignored; any other malformed line is an error naming it."""
    path = Path(path)
    out: dict[str, TrialRecord] = {}
    if not path.exists():
        return out
    lines = path.read_bytes().split(b"\n")
    for i, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            d = json.loads(raw)
            rec = TrialRecord(
                key=d["key"],
                config_digest=d["config"],
                result=d["result"],
                error=d["error"],
                wall_s=float(d.get("wall_s", 0.0)),
            )
        except (ValueError, KeyError, TypeError) as exc:
            if i == len(lines):  # the last line, written when the campaign was killed
                break
            raise ValidationError(
                f"{path}:{i}: not a campaign record ({exc}); delete the file or pass another",
                "results",
            ) from exc
        out[rec.key] = rec
    return out


def _truncate_torn_tail(path: Path) -> None:
    """Cut a torn last line so the next record starts on a line of its own."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


def _call(fn: Callable[[Any], dict], config: Any) -> tuple[dict | None, str | None, float]:
    """Run one trial where it lands (this process, a worker, a Ray task)."""
    t0 = time.perf_counter()
    try:
        result = fn(config)
        if not isinstance(result, dict):
            raise TypeError(f"a trial returns a dict, {fn.__qualname__} returned {type(result)}")
        json.dumps(result)  # fail here, with the trial named, not when writing the record
        return result, None, time.perf_counter() - t0
    except Exception as exc:
        tb = traceback.format_exc(limit=8)
        return None, f"{type(exc).__name__}: {exc}\n{tb}", time.perf_counter() - t0


def _worker_init() -> None:
    for k, v in _SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)


class _Sink:
    """Appends each record to the results file as it arrives (flushed and fsynced)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._fh = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            _truncate_torn_tail(path)
            self._fh = path.open("a", encoding="utf-8")

    def write(self, rec: TrialRecord) -> None:
        if self._fh is None:
            return
        self._fh.write(rec.to_line() + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


class _Progress:
    """A rich progress bar: trials done of total, failures, elapsed, ETA."""

    def __init__(self, label: str, total: int, done: int, failed: int, enabled: bool, console):
        self.enabled = enabled
        self.failed = failed
        self.console = console
        if not enabled:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("failures {task.fields[failures]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        self._bar.start()
        self._task = self._bar.add_task(label, total=total, completed=done, failures=failed)

    def print(self, *args) -> None:
        if self.console is not None:
            self.console.print(*args)

    def advance(self, rec: TrialRecord) -> None:
        self.failed += not rec.ok
        if self.enabled:
            self._bar.update(self._task, advance=1, failures=self.failed)

    def close(self) -> None:
        if self.enabled:
            self._bar.stop()


def _validate(trials: Sequence[Trial]) -> None:
    seen: set[str] = set()
    for t in trials:
        if t.key in seen:
            raise ValidationError(f"two trials share the key {t.key!r}; keys must be unique", "key")
        seen.add(t.key)
        if "<locals>" in t.fn.__qualname__ or t.fn.__name__ == "<lambda>":
            raise ValidationError(
                f"trial {t.key!r}: {t.fn.__qualname__} is not a module-level function "
                "(workers import it by name)",
                "fn",
            )


def run_campaign(
    trials: Sequence[Trial],
    *,
    workers: int | None = 1,
    ray: str | None = None,
    results_path: str | Path | None = None,
    label: str = "campaign",
    progress: bool = True,
    console=None,
    on_record: Callable[[TrialRecord, Trial], None] | None = None,
    fresh: bool = False,
    results_dir: str | Path | None = None,
) -> CampaignResult:
    """Run `trials`; returns their records in the trials' order.

    workers: processes (1: this process; None: the machine's cores); with `ray`, the CPUs of the
    local Ray started for the campaign (ignored on a cluster). ray: None: no Ray; "": a local
    Ray; an address ("auto", "host:6379", "ray://host:10001"): that cluster. results_path: the
    JSON-lines file each finished trial is appended to and a rerun resumes from (None: memory
    only); results_dir: without `results_path`, the file `<label>-<digest of the trials>.jsonl`
    in that folder (the same trials resume, others get their own); fresh: start it anew. on_record: called in this process with each record as it
    arrives (printing per-trial lines). Raises `ValidationError` for duplicate keys, a trial
    function that is not module-level, `workers` < 1 or a results file whose trial of the same
    key had another config."""
    from rich.console import Console

    _validate(trials)
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise ValidationError(f"must be >= 1, got {n_workers}", "workers")
    console = console or Console(stderr=True)
    path = Path(results_path) if results_path is not None else None
    if path is None and results_dir is not None:
        path = Path(results_dir) / f"{label}-{trials_digest(trials)}.jsonl"
    if path is not None and fresh and path.exists():
        path.unlink()
    digests = {t.key: config_digest(t.fn, t.config) for t in trials}
    held = read_records(path) if path is not None else {}
    for key, rec in held.items():
        if key in digests and rec.config_digest != digests[key]:
            raise ValidationError(
                f"{path} holds trial {key!r} run with another config; pass --fresh to redo the "
                "campaign or another results file",
                "results",
            )
    done = {t.key: held[t.key] for t in trials if t.key in held}
    todo = [t for t in trials if t.key not in done]
    backend: Backend = "ray" if ray is not None else ("serial" if n_workers == 1 else "processes")
    bar = _Progress(
        label,
        len(trials),
        len(done),
        sum(not r.ok for r in done.values()),
        progress,
        console,
    )
    if done and path is not None:
        bar.print(
            f"resuming {path}: {len(done)} of {len(trials)} trials already done, {len(todo)} to run"
        )
    sink = _Sink(path)
    by_key = {t.key: t for t in trials}
    got: dict[str, TrialRecord] = {}

    def take(key: str, out: tuple[dict | None, str | None, float]) -> None:
        result, error, wall = out
        rec = TrialRecord(key, digests[key], result, error, wall)
        got[key] = rec
        sink.write(rec)
        bar.advance(rec)
        if on_record is not None:
            on_record(rec, by_key[key])

    t0 = time.perf_counter()
    try:
        if not todo:
            pass
        elif backend == "serial":
            for t in todo:
                take(t.key, _call(t.fn, t.config))
        elif backend == "processes":
            _run_processes(todo, min(n_workers, len(todo)), take)
        else:
            _run_ray(todo, ray or "", n_workers, take)
    finally:
        sink.close()
        bar.close()
    wall = time.perf_counter() - t0
    records = [done.get(t.key) or got[t.key] for t in trials]
    return CampaignResult(
        records=records,
        executed=[t.key for t in todo],
        backend=backend,
        workers=n_workers,
        wall_s=wall,
        results_path=path,
    )


def _run_processes(todo: Iterable[Trial], n: int, take) -> None:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init) as pool:
        pending = {pool.submit(_call, t.fn, t.config): t.key for t in todo}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                key = pending.pop(fut)
                try:
                    out = fut.result()
                except Exception as exc:  # the worker process died (killed, out of memory)
                    out = (None, f"{type(exc).__name__}: worker lost: {exc}", 0.0)
                take(key, out)


def _run_ray(todo: Sequence[Trial], address: str, n_cpus: int, take) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ValidationError(
            "Ray is not installed: pip install 'rapid-disassembly[cluster]' (on every node)",
            "--ray",
        ) from exc
    started = not ray.is_initialized()
    if started:
        env = {"env_vars": dict(_SINGLE_THREAD_ENV)}
        if address:
            ray.init(address=address, runtime_env=env, log_to_driver=False)
        else:
            ray.init(
                num_cpus=n_cpus,
                include_dashboard=False,
                runtime_env=env,
                log_to_driver=False,
            )
    try:
        remote = ray.remote(num_cpus=1, max_retries=2)(_call)
        pending = {remote.remote(t.fn, t.config): t.key for t in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                key = pending.pop(ref)
                try:
                    out = ray.get(ref)
                except Exception as exc:  # the task's worker or node was lost
                    out = (None, f"{type(exc).__name__}: ray task lost: {exc}", 0.0)
                take(key, out)
    finally:
        if started:
            ray.shutdown()
