"""`ConsoleServer`: the operator's web console (Starlette on uvicorn), the cell's cockpit.

It sits on top of the skills, never on devices or tables (DESIGN: the console calls skills): it
reads the records through the typed read view `rapid.skills.views.CellRecords` (its own read-only
connection, so it may run in another process) and the run's device recording (`LiveFeed`), and
acts only through `WebOperator` (answers), `RunControl` (pause / resume / stop), the safety policy
(`rapid.skills.safety`: an operator's confirmation of a hazardous step), the step review
(`rapid.skills.review`: reject a detection, add a fastener, approve a robot step) and the agent's
chat (`ChatDesk`). Without them it is a read-only view of a store.

Live: one watcher thread keeps every view current (`ConsoleState`) and `GET /api/stream` pushes
each change to the page as Server-Sent Events; the JSON views below answer from the same cache.

API (JSON; an error is `{"error": "..."}` with a 4xx / 5xx status and changes nothing):

    GET  /api/status                 plan, pack size, steps (counts, safety, confirmation, times),
                                     totals, latest run, control, operator, review, chat, live
    GET  /api/parts?step=&state=     parts in plan order with position and who removed them
    GET  /api/parts/<id>             one part's history and attempts
    GET  /api/events?since=&limit=&run=&plan=&kind=&part=   the event log, filtered
    GET  /api/requests               the operator requests waiting for an answer
    GET  /api/detections             stored detections, drawn on the latest frame
    GET  /api/camera                 the latest frame's index, size, time; /api/camera/frame.jpg
    GET  /api/current                the attempts, the trace of the attempt in progress
    GET  /api/attempts/<n>/trace     one attempt's current trace and judged signature
    GET  /api/review                 the robot step waiting for the operator's approval
    GET  /api/runs                   the plan's runs, the job's report and its plots
    GET  /api/chat                   the agent chat's transcript
    GET  /api/stream                 Server-Sent Events: each view when it changes, new events
    POST /api/requests/<id>          {"answer": "done", "operator": "A. Jensen"}
    POST /api/steps/<id>/confirm     {"operator": "A. Jensen"} (`"confirmed": false` withdraws)
    POST /api/control                {"action": "pause" | "resume" | "stop"}
    POST /api/review/<step>/approve  {"operator": ...}; .../decline {"operator", "reason"}
    POST /api/review/reject          {"detection_id": 17, "operator", "reason"}
    POST /api/review/add             {"step", "position": [x, y] | "pixel": [u, v], "operator",
                                     "reason"[, "label"]}
    POST /api/chat                   {"instruction": "move the robot 0.05 m forward"}

Safe by default (`rapid.guard`, the rule the MCP server and the bridge share): it binds 127.0.0.1
unless told otherwise; on loopback a request naming another `Host` is refused (403), so is an
`Origin` other than the console's own (403); bound beyond loopback it requires an operator token
(`Authorization: Bearer <token>` on every API request, or `?token=` for the event stream; 401
without; starting without one is refused) and the page takes it once as `/?token=...`. Bodies
must be `application/json` (415), at most 64 KiB (413), UTF-8, nested at most 8 deep, with no
runaway number literal (400), all checked before any parser; an unknown route is a JSON 404, a
method a route does not take a JSON 405 with `Allow`, a request the HTTP parser refuses a JSON 400.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from rapid import bounds
from rapid.cell.spec import CellSpec
from rapid.errors import RapidError, ValidationError
from rapid.guard import Guard, GuardMiddleware, check_bind
from rapid.hmi.chat import ChatBusy, ChatDesk
from rapid.hmi.live import LiveFeed
from rapid.hmi.operator import WebOperator
from rapid.hmi.state import ConsoleState, read_report
from rapid.skills.control import RunControl
from rapid.skills.review import StepReview
from rapid.skills.safety import SafetyPolicy
from rapid.skills.views import CellRecords

__all__ = ["ConsoleServer", "MAX_BODY_BYTES", "MAX_JSON_DEPTH", "CONTROL_ACTIONS"]

MAX_BODY_BYTES = 64 * 1024
MAX_JSON_DEPTH = 8
CONTROL_ACTIONS = ("pause", "resume", "stop")
STATIC_DIR = Path(__file__).parent / "static"
_STATIC = {
    "app.js": "text/javascript; charset=utf-8",
    "views.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
_STATES = CellRecords.states()
_REPORT_FILE = re.compile(r"^[A-Za-z0-9_.-]{1,100}\.(png|json|md)$")
DEFAULT_EVENTS = 100
"""Events `GET /api/events` answers without `limit`."""
RUNS_EVERY_S = 0.5
"""The runs' summaries (removals, cell time) are read at most this often between run events."""
KEEPALIVE_S = 10.0
"""An idle event stream sends a comment this often [s] (a proxy or a client sees it alive)."""


class _HttpError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class ConsoleServer:
    """The web console on `host:port` (port 0: any free port; see `url`).

    Args:
        store_path: the SQLite store to show (opened read-only).
        plan_id: the plan (None: the store's only plan).
        operator: the session's `WebOperator` (None: no requests to answer).
        control: the session's `RunControl` (None: no run control).
        safety: the session's `SafetyPolicy` (None: confirmations are refused, view only).
        review: the job's `StepReview` (None: robot steps start without review).
        live: the run's `LiveFeed` (None: no camera frame, no current traces).
        chat: a `ChatDesk` (None: no agent chat).
        spec: the cell (the pack's size for the map; default: the research cell).
        report_dir: where the job writes `report.json` and its plots (None: the store's folder).
        host, port: where to listen.
        token: the operator token (required unless `host` is a loopback address; >= 16 chars).
    """

    def __init__(
        self,
        store_path: str | Path,
        *,
        plan_id: str | None = None,
        operator: WebOperator | None = None,
        control: RunControl | None = None,
        safety: SafetyPolicy | None = None,
        review: StepReview | None = None,
        live: LiveFeed | None = None,
        chat: ChatDesk | None = None,
        spec: CellSpec | None = None,
        report_dir: str | Path | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None = None,
    ) -> None:
        check_bind(host, token, what="the console (and, attached to a run, its controls)")
        self.token = token
        self.host = host
        self.records = CellRecords.open(store_path, plan_id)
        try:
            plan = self.records.plan()
            for name, obj in (("safety", safety), ("review", review)):
                if obj is not None and obj.plan_id != plan.id:
                    raise ValidationError(
                        f"the {name} object is of plan {obj.plan_id!r}, the console shows "
                        f"{plan.id!r}",
                        path=name,
                    )
        except BaseException:
            self.records.close()
            raise
        self.store_path = Path(store_path)
        self.report_dir = Path(report_dir) if report_dir is not None else self.store_path.parent
        self.plan_id = plan.id
        self.spec = spec or CellSpec.default()
        self._plan_info = {
            "id": plan.id,
            "name": plan.name,
            "battery_model": plan.battery_model,
            "pack_size_m": list(self.spec.battery.size_m),
        }
        self._steps = [
            {"id": st.id, "name": st.name, "actor": st.actor, "hazards": list(st.hazards)}
            for st in plan.steps
        ]
        self._step_ids = {st["id"] for st in self._steps}
        self.operator = operator
        self.control = control
        self.safety = safety
        self.review = review
        self.live = live
        self.chat = chat
        self._parts: dict[str, Any] | None = None  # the parts view's last read
        self._decisions: tuple[int, dict] | None = None
        self._runs_cache: tuple[int, float, list] | None = None
        self.state = self._build_state(plan)
        self._closing = False
        self._uv: Any = None
        self._thread: threading.Thread | None = None
        try:
            self._sock = _bind(host, port)
        except BaseException:
            self.records.close()
            raise
        self.port = int(self._sock.getsockname()[1])

    # ---- lifecycle ----------------------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def _server(self):
        import uvicorn

        from rapid.hmi.app import build_app, console_protocol

        guard = Guard(
            self.host,
            token=self.token,
            same_origin=True,
            query_token=True,
            token_exempt=lambda path: not path.startswith("/api/"),
        )
        app = GuardMiddleware(
            build_app(self),
            guard,
            max_body_bytes=MAX_BODY_BYTES,
            max_depth=MAX_JSON_DEPTH,
            require_json=True,
        )
        config = uvicorn.Config(
            app,
            log_level="warning",
            lifespan="off",
            http=console_protocol(self, guard),
            ws="none",
            timeout_graceful_shutdown=2,
            timeout_keep_alive=10,
            backlog=2048,
        )
        return uvicorn.Server(config)

    def start(self, timeout_s: float = 20.0) -> ConsoleServer:
        """Serve in a background thread; returns self once it listens."""
        if self._thread is not None:
            return self
        self.state.start()
        self._uv = self._server()
        self._thread = threading.Thread(
            target=self._uv.run, kwargs={"sockets": [self._sock]}, name="rapid-console", daemon=True
        )
        self._thread.start()
        t0 = time.monotonic()
        while not self._uv.started:
            if not self._thread.is_alive() or time.monotonic() - t0 > timeout_s:
                self.close()
                raise RapidError(f"the console did not start on {self.url}")
            time.sleep(0.01)
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted (Ctrl-C)."""
        self.state.start()
        self._uv = self._server()
        try:
            self._uv.run(sockets=[self._sock])
        finally:
            self._closing = True
            self.state.close()

    def close(self) -> None:
        """Stop serving (open event streams end) and close the store connection."""
        self._closing = True
        self.state.refresh(force=True)  # wakes the streams, which see `_closing` and end
        if self._uv is not None:
            self._uv.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self.state.close()
        self._sock.close()
        self.records.close()

    def __enter__(self) -> ConsoleServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closing(self) -> bool:
        return self._closing

    # ---- the views (built by the watcher thread) ----------------------------------------------
    def _build_state(self, plan) -> ConsoleState:
        step_of = {pid: st.id for st in plan.steps for pid in st.part_ids}
        state = ConsoleState(self.records, step_of=step_of)
        op, ctl, rev, chat, live = self.operator, self.control, self.review, self.chat, self.live
        state.sources = {
            "control": lambda: None if ctl is None else (ctl.paused, ctl.stopped),
            "operator": lambda: (
                None if op is None else (tuple(r.id for r in op.pending()), len(op.answered))
            ),
            "review": lambda: None if rev is None else id(rev.pending()),
            "chat": lambda: None if chat is None else chat.token(),
            "frame": lambda: None if live is None else live.token()[0],
            # the current streams at 500 Hz: its view follows every 100 samples (5 Hz)
            "current": lambda: None if live is None else live.token()[1] // 100,
            "report": self._report_token,
        }
        store = {"store"}
        state.views = {
            "status": (self._status, frozenset(store | {"control", "operator", "review", "chat"})),
            "parts": (self._parts_view, frozenset(store)),
            "requests": (self._requests_view, frozenset({"operator"})),
            "review": (self._review_view, frozenset(store | {"review"})),
            "detections": (self._detections_view, frozenset(store | {"frame"})),
            "camera": (self._camera_view, frozenset({"frame"})),
            "current": (self._current_view, frozenset(store | {"current"})),
            "runs": (self._runs_view, frozenset(store | {"report"})),
            "chat": (self._chat_view, frozenset({"chat"})),
            # `GET /api/events` (the latest 100, what a page loads first), ready to send
            "events": (self._latest_events_view, frozenset(store)),
        }
        return state

    def _step_decisions(self) -> dict[str, tuple[str, dict | None]]:
        """Each step's safety decision (the policy's code) and confirmation, asked of the
        policy again only after a step event (a confirmation, a withdrawal) came."""
        key = self.state.fold.step_events
        if self._decisions is None or self._decisions[0] != key:
            out = {}
            for st in self._steps:
                decision = self.records.step_decision(st["id"])
                conf = decision.confirmation or (
                    self.records.confirmation(st["id"]) if st["hazards"] else None
                )
                out[st["id"]] = (decision.code.value, None if conf is None else conf.as_dict())
            self._decisions = (key, out)
        return self._decisions[1]

    def _run_summaries(self) -> list[dict[str, Any]]:
        """The runs' summaries, read again after a run event or `RUNS_EVERY_S` (their counts
        and cell time move with every part)."""
        key = self.state.fold.run_events
        now = time.monotonic()
        cached = self._runs_cache
        if cached is None or cached[0] != key or now - cached[1] > RUNS_EVERY_S:
            self._runs_cache = (key, now, self.records.run_summaries())
        return self._runs_cache[2]

    def _report_token(self) -> tuple[tuple[str, float], ...]:
        """The report's files and their times: a change shows the new report and plots."""
        try:
            entries = list(os.scandir(self.report_dir))
        except OSError:
            return ()
        return tuple(
            sorted((e.name, e.stat().st_mtime) for e in entries if _REPORT_FILE.match(e.name))
        )

    def _status(self) -> dict[str, Any]:
        counts = self.records.step_counts()
        times = self.state.step_times()
        steps = []
        decisions = self._step_decisions()
        for st in self._steps:
            decision, conf = decisions[st["id"]]
            t = times.get(st["id"])
            if t is not None and self.live is not None:
                first = self.live.cell_of_wall(t["first_at"])
                last = self.live.cell_of_wall(t["first_at"] + t["wall_s"])
                t = {**t, "sim_s": round(last - first, 2)}
            steps.append(
                {
                    **st,
                    "counts": counts.get(st["id"], {}),
                    "robot": decision,
                    "confirmation": conf,
                    "times": t,
                }
            )
        totals: dict[str, int] = {}
        for c in counts.values():
            for state, n in c.items():
                totals[state] = totals.get(state, 0) + n
        runs = self._run_summaries()
        ctl = self.control
        pending = None if self.review is None else self.review.pending()
        return {
            "plan": self._plan_info,
            "steps": steps,
            "totals": totals,
            "run": runs[-1] if runs else None,
            "control": {
                "attached": ctl is not None,
                "state": None
                if ctl is None
                else ("stopped" if ctl.stopped else "paused" if ctl.paused else "running"),
            },
            "operator": {
                "attached": self.operator is not None,
                "pending": len(self.operator.pending()) if self.operator else 0,
            },
            "safety": {"attached": self.safety is not None},
            "review": {
                "attached": self.review is not None,
                "pending": None if pending is None else pending.as_dict(),
            },
            "chat": {"attached": self.chat is not None},
            "live": {"attached": self.live is not None},
            "last_event_seq": self.state.fold.last_seq,
            "error": self.state.error,
        }

    def _parts_view(self) -> dict[str, Any]:
        """Every part in plan order; after the first read only the parts whose events came
        since are read again (a removal costs one part's query, not the plan's)."""
        who = dict(self.state.fold.who)
        dirty = self.state.take_dirty_parts()
        if dirty is None or self._parts is None:
            self._parts = {p.id: p for p in self.records.parts()}
        else:
            for pid in dirty:
                if pid in self._parts:
                    self._parts[pid] = self.records.part(pid)
        return {
            "parts": [
                {
                    "id": p.id,
                    "step": p.step_id,
                    "label": p.label,
                    "kind": p.kind,
                    "state": p.state,
                    "attempts": p.attempts,
                    "source": p.source,
                    "confidence": p.confidence,
                    "registered": p.registered,
                    "position_battery_m": p.position_battery_m,
                    "fastener": p.kind in ("screw", "nut", "bolt"),
                    "removed_by": who.get(p.id) if p.state == "removed" else None,
                }
                for p in self._parts.values()
            ]
        }

    def _latest_events_view(self) -> dict[str, Any]:
        return {
            "events": self.state.latest_events(DEFAULT_EVENTS),
            "last_seq": self.state.fold.last_seq,
        }

    def _requests_view(self) -> dict[str, Any]:
        op = self.operator
        return {
            "attached": op is not None,
            "pending": [r.to_json() for r in op.pending()] if op else [],
            "answered": [
                {**r.to_json(), "answer": r.answer, "operator": r.answered_by}
                for r in (op.answered[-5:] if op else [])
            ],
        }

    def _review_view(self) -> dict[str, Any]:
        rev = self.review
        pending = None if rev is None else rev.pending()
        actions = self.state.fold.operator_actions[-50:]
        return {
            "attached": rev is not None,
            "pending": None if pending is None else pending.as_dict(),
            "operator_actions": actions,
        }

    def _detections_view(self) -> dict[str, Any]:
        """The stored detections, each drawn on the latest frame: its centroid (`world`) and the
        corners of its extent projected with that frame's intrinsics and pose (all at once)."""
        dets = self.records.detections(500, include_rejected=True)
        frame = None if self.live is None else self.live.latest_frame()
        info = None if frame is None else frame[0]
        out = [dict(d.as_dict(), uv=None, box_uv=None) for d in dets]
        world = [i for i, d in enumerate(dets) if d.frame == "world"]
        if info is not None and world:
            c = np.array([dets[i].centroid_m for i in world], dtype=float)
            half = 0.5 * np.array(
                [dets[i].extent_m or (0.012, 0.012, 0.0) for i in world], dtype=float
            )
            signs = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=float)
            corners = c[:, None, :] + np.concatenate(
                [signs[None, :, :] * half[:, None, :2], np.zeros((len(world), 4, 1))], axis=2
            )
            uv_c = info.project_many(c)
            uv_k = info.project_many(corners.reshape(-1, 3)).reshape(len(world), 4, 2)
            for k, i in enumerate(world):
                u, v = uv_c[k]
                if not (np.isfinite(u) and 0 <= u < info.width and 0 <= v < info.height):
                    continue
                out[i]["uv"] = [round(float(u), 1), round(float(v), 1)]
                pts = uv_k[k][np.isfinite(uv_k[k]).all(axis=1)]
                if len(pts):
                    lo, hi = pts.min(axis=0), pts.max(axis=0)
                    out[i]["box_uv"] = [round(float(x), 1) for x in (*lo, *hi)]
        return {
            "frame": None if info is None else {"index": info.index, "t_s": info.t_s},
            "detections": out,
        }

    def _camera_view(self) -> dict[str, Any]:
        frame = None if self.live is None else self.live.latest_frame()
        if frame is None:
            return {"attached": self.live is not None, "frame": None}
        info = frame[0]
        return {
            "attached": True,
            "frame": {
                "index": info.index,
                "t_s": round(info.t_s, 3),
                "width": info.width,
                "height": info.height,
            },
        }

    def _current_view(self) -> dict[str, Any]:
        attempts = [a.as_dict() for a in self.state.attempts()]
        in_progress = next((a for a in reversed(attempts) if a["ended_at"] is None), None)
        trace = None
        if self.live is not None:
            a = in_progress or (attempts[-1] if attempts else None)
            if a is not None:
                trace = {"attempt": a["n"], **self._trace_of(a)}
        return {
            "live": self.live is not None,
            "attempts": attempts[-200:],
            "in_progress": in_progress,
            "trace": trace,
        }

    def _trace_of(self, attempt: dict[str, Any]) -> dict[str, Any]:
        assert self.live is not None
        t0 = self.live.cell_of_wall(attempt["started_at"])
        t1 = None if attempt["ended_at"] is None else self.live.cell_of_wall(attempt["ended_at"])
        return self.live.trace(t0, t1)

    def _runs_view(self) -> dict[str, Any]:
        runs = [dict(r) for r in self._run_summaries()]
        for r in runs:
            log = self.store_path.parent / f"run-{int(r['id'])}.mcap"
            r["log"] = log.name if log.exists() else None
        report = read_report(self.report_dir)
        plots = (
            sorted(p.name for p in self.report_dir.glob("*.png") if _REPORT_FILE.match(p.name))
            if self.report_dir.is_dir()
            else []
        )
        files = [n for n in ("report.md", "report.json") if (self.report_dir / n).is_file()]
        return {"runs": runs, "report": report, "plots": plots, "files": files}

    def _chat_view(self) -> dict[str, Any]:
        if self.chat is None:
            return {"attached": False, "messages": []}
        return self.chat.view()

    # ---- the API (called by the app's handlers) -----------------------------------------------
    def parts(self, step: str | None, state: str | None) -> dict[str, Any]:
        if step is not None and step not in self._step_ids:
            raise _HttpError(400, f"unknown step {step!r}")
        if state is not None and state not in _STATES:
            raise _HttpError(400, f"unknown state {state!r}; one of {_STATES}")
        parts = self.state.value_of("parts")["parts"]
        return {
            "parts": [
                p
                for p in parts
                if (step is None or p["step"] == step) and (state is None or p["state"] == state)
            ]
        }

    def part(self, part_id: str) -> dict[str, Any]:
        parts = {p["id"]: p for p in self.state.value_of("parts")["parts"]}
        if part_id not in parts:
            raise _HttpError(404, f"no part {part_id!r} in the plan")
        return {"part": parts[part_id], **self.state.part_detail(part_id)}

    def events(self, query: dict[str, str]) -> dict[str, Any]:
        limit = _int(query, "limit", DEFAULT_EVENTS, 1, 1000)
        since = _int(query, "since", None, 0, 2**63 - 1)  # SQLite's INTEGER
        run = _int(query, "run", None, 0, 2**63 - 1)
        filters = {
            "run_id": run,
            "plan_id": query.get("plan"),
            "kind": query.get("kind"),
            "part_id": query.get("part"),
        }
        last = self.state.fold.last_seq
        if since is None:
            events = self.state.latest_events(limit, **filters)
        else:
            events = self.state.events_after(since, limit, **filters)
        return {"events": events, "last_seq": last}

    def attempt_trace(self, n: int) -> dict[str, Any]:
        attempts = self.state.attempts()
        if not 1 <= n <= len(attempts):
            raise _HttpError(404, f"no attempt {n} (attempts 1 to {len(attempts)})")
        a = attempts[n - 1].as_dict()
        if self.live is None:
            return {"attempt": a, "trace": None, "why": "no device recording attached"}
        return {"attempt": a, "trace": self._trace_of(a)}

    def frame_jpeg(self) -> bytes:
        frame = None if self.live is None else self.live.latest_frame()
        if frame is None:
            raise _HttpError(404, "no camera frame recorded yet")
        return frame[1]

    def report_file(self, name: str) -> Path:
        path = self.report_dir / name
        if not _REPORT_FILE.match(name) or not path.is_file():
            raise _HttpError(404, f"no report file {name!r}")
        return path

    def answer(self, request_id: str, body: dict[str, Any]) -> dict[str, Any]:
        """`POST /api/requests/<id>`: answer one open request."""
        if self.operator is None:
            raise _HttpError(409, "no operator channel is attached to this console")
        try:
            rid = int(request_id)
        except ValueError:
            raise _HttpError(404, f"no operator request {request_id!r}") from None
        _fields(body, {"answer", "operator"})
        try:
            req = self.operator.answer(rid, body.get("answer"), body.get("operator"))
        except ValidationError as exc:
            raise _HttpError(404 if exc.path == "id" else 400, str(exc)) from None
        return {"id": req.id, "answer": req.answer, "operator": req.answered_by}

    def confirm(self, step_id: str, body: dict[str, Any]) -> dict[str, Any]:
        """`POST /api/steps/<id>/confirm`: an operator confirms (or withdraws) a hazardous step."""
        if step_id not in self._step_ids:
            raise _HttpError(404, f"no step {step_id!r} in the plan")
        _fields(body, {"operator", "confirmed"})
        confirmed = body.get("confirmed", True)
        if not isinstance(confirmed, bool):
            raise _HttpError(400, "confirmed must be true or false")
        if self.safety is None:
            raise _HttpError(
                409,
                "this console is view only: confirm on the console of the running job, or with "
                "`rapid confirm --store ... --step ... --operator ...`",
            )
        operator = body.get("operator")
        if confirmed:
            conf = self.safety.confirm(step_id, operator)
            return {"step_id": step_id, "confirmation": conf.as_dict()}
        self.safety.decline(step_id, operator)
        return {"step_id": step_id, "confirmation": None}

    def act(self, body: dict[str, Any]) -> dict[str, Any]:
        """`POST /api/control`: pause, resume or stop the attached run."""
        _fields(body, {"action"})
        action = body.get("action")
        if action not in CONTROL_ACTIONS:
            raise _HttpError(400, f"action must be one of {CONTROL_ACTIONS}, got {action!r}")
        if self.control is None:
            raise _HttpError(409, "no run is attached to this console")
        if self.control.stopped and action != "stop":
            raise _HttpError(409, f"the run was stopped; cannot {action}")
        getattr(self.control, action)()
        ctl = self.control
        state = "stopped" if ctl.stopped else "paused" if ctl.paused else "running"
        return {"action": action, "control": {"attached": True, "state": state}}

    def _review(self) -> StepReview:
        if self.review is None:
            raise _HttpError(
                409, "robot steps are not reviewed in this console (run with --review)"
            )
        return self.review

    @staticmethod
    def _not_waiting(exc: ValidationError) -> _HttpError:
        """A review action on a step that is not waiting is a conflict (409), else a 400."""
        return _HttpError(409 if exc.path == "step_id" else 400, str(exc))

    def approve(self, step_id: str, body: dict[str, Any]) -> dict[str, Any]:
        _fields(body, {"operator"})
        try:
            review = self._review().approve(step_id, body.get("operator"))
        except ValidationError as exc:
            raise self._not_waiting(exc) from None
        return {"step_id": step_id, "decision": review.decision, "operator": review.operator}

    def decline(self, step_id: str, body: dict[str, Any]) -> dict[str, Any]:
        _fields(body, {"operator", "reason"})
        try:
            review = self._review().decline(step_id, body.get("operator"), body.get("reason"))
        except ValidationError as exc:
            raise self._not_waiting(exc) from None
        return {"step_id": step_id, "decision": review.decision, "operator": review.operator}

    def reject_detection(self, body: dict[str, Any]) -> dict[str, Any]:
        _fields(body, {"detection_id", "operator", "reason"})
        try:
            out = self._review().reject_detection(
                body.get("detection_id"), body.get("operator"), body.get("reason")
            )
        except ValidationError as exc:
            raise self._not_waiting(exc) from None
        return out

    def add_fastener(self, body: dict[str, Any]) -> dict[str, Any]:
        _fields(body, {"step", "position", "pixel", "operator", "reason", "label"})
        review = self._review()
        step = body.get("step")
        if step not in self._step_ids:
            raise _HttpError(404, f"no step {step!r} in the plan")
        if ("position" in body) == ("pixel" in body):
            raise _HttpError(400, "give either position [x, y] (battery, m) or pixel [u, v]")
        position = body.get("position")
        if "pixel" in body:
            position = self._pixel_to_battery(body["pixel"], step)
        try:
            pid = review.add_fastener(
                step,
                position,
                operator=body.get("operator"),
                reason=body.get("reason"),
                label=body.get("label", "screw"),
            )
        except ValidationError as exc:
            raise self._not_waiting(exc) from None
        return {"part_id": pid, "position_battery_m": list(position)}

    def _pixel_to_battery(self, pixel: Any, step: str) -> list[float]:
        """The pack-top point under pixel (u, v) of the latest frame, in `battery` [m]."""
        frame = None if self.live is None else self.live.latest_frame()
        if frame is None:
            raise _HttpError(409, "no camera frame to click on: add the fastener on the map")
        info = frame[0]
        if not isinstance(pixel, list) or len(pixel) != 2:
            raise _HttpError(400, "pixel must be [u, v]")
        u = bounds.number(pixel[0], "pixel[0]", lo=0, hi=info.width)
        v = bounds.number(pixel[1], "pixel[1]", lo=0, hi=info.height)
        T_wb = self.spec.T_world_battery()
        posed = [p for p in self.records.parts(step=step) if p.position_battery_m is not None]
        z_b = posed[0].position_battery_m[2] if posed else 0.5 * self.spec.battery.size_m[2]
        z_world = float((T_wb @ np.array([0.0, 0.0, z_b, 1.0]))[2])
        p_world = info.ray_to_plane(u, v, z_world)
        if p_world is None:
            raise _HttpError(400, f"pixel ({u:.0f}, {v:.0f}) does not look at the pack")
        p_b = np.linalg.inv(T_wb) @ np.array([*p_world, 1.0])
        return [round(float(p_b[0]), 4), round(float(p_b[1]), 4), round(float(z_b), 4)]

    def send_chat(self, body: dict[str, Any]) -> dict[str, Any]:
        _fields(body, {"instruction", "operator"})
        if self.chat is None:
            raise _HttpError(
                409, "no agent is attached to this console (rapid console --agent ...)"
            )
        try:
            mid = self.chat.send(body.get("instruction"), body.get("operator"))
        except ChatBusy as exc:
            raise _HttpError(409, str(exc)) from None
        return {"id": mid, "model": self.chat.model_name}


def _bind(host: str, port: int):
    """A listening socket on `host:port` (bound here, so a port in use fails the constructor)."""
    import socket

    family = socket.AF_INET6 if ":" in host.strip("[]") else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), port))
        sock.listen(2048)
    except BaseException:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def _fields(body: dict[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(body) - allowed)
    if unknown:
        raise _HttpError(400, f"unknown field(s) {unknown}; allowed: {sorted(allowed)}")


def _int(query: dict[str, str], key: str, default: int | None, lo: int, hi: int) -> int | None:
    raw = query.get(key)
    if raw is None:
        return default
    try:
        v = int(raw)
    except ValueError:
        raise _HttpError(400, f"{key} must be an integer, got {raw[:40]!r}") from None
    if v < lo or v > hi:
        raise _HttpError(400, f"{key} must be in [{lo}, {hi}], got {v}")
    return v


def _sse(name: str, data: bytes) -> bytes:
    return b"event: " + name.encode() + b"\ndata: " + data + b"\n\n"


async def event_stream(console: ConsoleServer, since: int | None):
    """The page's event stream: every view once, then each view when it changes and the new
    events of the log, until the client goes or the console closes."""
    state = console.state
    wake = state.subscribe()
    seen: dict[str, int] = {}
    last_seq = state.fold.last_seq if since is None else since
    try:
        yield b"retry: 1000\n\n"
        while not console.closing:
            wake.clear()
            for name, data in state.changed_since(seen):
                if name != "events":  # the stream sends the log's new events itself, below
                    yield _sse(name, data)
            new = state.events_after(last_seq, 500)
            if new:
                last_seq = new[-1]["seq"]
                yield _sse("events", json.dumps(new, default=str).encode())
            if console.closing:
                break
            try:
                await asyncio.wait_for(wake.wait(), KEEPALIVE_S)
            except TimeoutError:
                yield b": keep-alive\n\n"
    finally:
        state.unsubscribe(wake)
