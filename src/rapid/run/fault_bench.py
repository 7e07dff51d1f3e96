"""The fault campaign: every simulator fault injected into the main job at a seeded moment.

    rapid bench faults --trials 2 --seed 0          # 2 trials per fault kind, plus the reference

A trial runs the main job (`run_job`, the twin cell: gantry and nut-runner over TCP/UDP sockets
against their simulators on simulated time) on a small plan (`small_plan`: the first robot step of
the Ioniq 5 template cut to a few fasteners, so a trial takes seconds), injects one fault into one
simulator at the first moment at or after `at_s` of cell time when that device moves (the gantry's
carriage or the nut-runner's motor), and checks what follows:

- the job stops, the run is recorded `paused` with the fault, the output holds exactly one
  `paused:` line and it names the device; no traceback;
- no motion after the fault: no `MOVE`/`HOME` reached the gantry controller after the trip and
  the carriage moved no further than its braking distance, the nut-runner's motor never started
  again, the twin arm's joints were never set again, until the job ended;
- `run_job(resume=True)` then finishes the plan: every event of the paused job is still in the
  store, unchanged and in order; no part was removed twice nor attempted after its removal; the
  final part states (and who removed each part: the robot or the operator) equal those of the
  uninterrupted reference run of the same seed.

The moments come from the reference run (the cell times at which each device moves) and the
campaign's seed; the trials are pure in their config (`rapid.campaign.runner`). The faults
(docs/protocols/faults.md): `drop` (the device closes the connection instead of answering, twice:
the driver's one retry fails too), `delay` (the reply comes `timeout + 0.5 s` late), `malformed`
(garbage instead of the reply), `stall` (the gantry's carriage stops following the profile),
`disconnect` (every connection to the device closed at once, a cable pull) and `jump` (the
gantry's encoder reading jumps by 50 mm).
"""

from __future__ import annotations

import contextlib
import io
import random
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rapid.cell.spec import CellSpec

__all__ = [
    "FAULT_KINDS",
    "FAULT_DEVICES",
    "FaultTrialConfig",
    "FaultInjector",
    "small_plan",
    "fault_trial",
    "plan_trials",
    "summarise",
]

FAULT_KINDS = ("drop", "delay", "malformed", "stall", "disconnect", "jump")
FAULT_DEVICES: dict[str, tuple[str, ...]] = {
    "drop": ("gantry", "nut-runner"),
    "delay": ("gantry", "nut-runner"),
    "malformed": ("gantry", "nut-runner"),
    "stall": ("gantry",),  # a jammed nut-runner is a seized fastener to the skills, not a fault
    "disconnect": ("gantry", "nut-runner"),
    "jump": ("gantry",),
}
"""The devices each fault is injected into (trials alternate between them)."""

REFERENCE = "none"
"""The `kind` of the uninterrupted reference trial."""


@dataclass(frozen=True)
class FaultTrialConfig:
    """One trial: `kind` (one of `FAULT_KINDS`, or `"none"`: the reference run) into `device`
    from cell time `at_s` [s] on; `seed`: the twin pack's; `parts`: fasteners of the small plan;
    `strategy`: the removal strategy."""

    kind: str
    device: str = "gantry"
    at_s: float = 0.0
    seed: int = 1
    parts: int = 3
    strategy: str = "servo_retry"


def small_plan(spec: CellSpec, parts: int = 3):
    """The Ioniq 5 template's first robot step (the large cover screws) cut to `parts` of its
    fasteners, spread over the step (first, last and between), as its own plan."""
    from rapid.plan.models import Plan
    from rapid.plan.templates import ioniq5

    plan = ioniq5(spec)
    step = plan.steps[0]
    n = len(step.parts)
    if not 1 <= parts <= n:
        from rapid.errors import ValidationError

        raise ValidationError(f"must be in [1, {n}], got {parts}", "parts")
    picked = sorted({round(i * (n - 1) / max(parts - 1, 1)) for i in range(parts)})
    cut = step.model_copy(update={"parts": [step.parts[i] for i in picked]})
    data = plan.model_copy(update={"id": f"{plan.id}-faults{parts}", "steps": [cut]}).model_dump()
    return Plan.model_validate(data)


# ---- injection and watching ----------------------------------------------------------------------
class FaultInjector:
    """Arms one fault in the twin cell's simulators (`on_cell` hook of the job) and watches what
    moves after the device guard trips.

    `kind` "none" injects nothing and records, at every advance of the cell clock, when each
    device moves (`active_s`): the reference run's moments."""

    def __init__(self, kind: str, device: str, at_s: float) -> None:
        self.kind, self.device, self.at_s = kind, device, at_s
        self.injected_at_s: float | None = None
        self.active_s: dict[str, list[float]] = {"gantry": [], "nut-runner": []}
        self.trip: dict[str, Any] | None = None
        self.arm_moves_after_trip = 0
        self._cell = None

    # the job calls this with the built cell (JobOptions.on_cell)
    def __call__(self, cell) -> None:
        self._cell = cell
        self.gantry_sim = cell.extras["gantry_sim"]
        self.nut_sim = cell.extras["nutrunner_sim"]
        world = cell.extras["world"]
        guard = cell.extras["device_guard"]
        guard.on_trip.append(self._on_trip)
        set_q = world.set_q

        def watched_set_q(q, *a, **kw):  # the twin arm's side: every joint update
            if self.trip is not None:
                self.arm_moves_after_trip += 1
            return set_q(q, *a, **kw)

        world.set_q = watched_set_q
        cell.clock.on_advance.append(self._on_advance)

    def _moving(self, device: str) -> bool:
        if device == "gantry":
            return self.gantry_sim.mover is not None
        return self.nut_sim.running

    def _on_advance(self, t: float) -> None:
        if self.kind == REFERENCE:
            for device in self.active_s:
                if self._moving(device):
                    self.active_s[device].append(round(t, 4))
            return
        if self.injected_at_s is not None or t < self.at_s or not self._moving(self.device):
            return
        self.injected_at_s = t
        sim = self.gantry_sim if self.device == "gantry" else self.nut_sim
        timeout_s = self._cell.spec.devices.timeout_s
        if self.kind == "drop":
            sim.faults.add("drop", count=2)  # the request and the driver's one retry
        elif self.kind == "delay":
            sim.faults.add("delay", delay_s=timeout_s + 0.5)
        elif self.kind == "malformed":
            sim.faults.add("malformed")
        elif self.kind == "stall":
            sim.faults.add("stall", after_m=0.002)
        elif self.kind == "jump":
            sim.faults.add("jump", jump_m=0.05)
        elif self.kind == "disconnect":
            sim.drop_all()
        else:
            raise ValueError(f"unknown fault kind {self.kind!r}")

    def _on_trip(self, fault) -> None:
        axis = self.gantry_sim.axis
        self.trip = {
            "fault": fault.as_dict(),
            "gantry_commands": len(self.gantry_sim.commands),
            "gantry_p_m": self.gantry_sim.true_position_m,
            "gantry_v_m_s": axis.v,
            "motor_log": len(self.nut_sim.motor_log),
        }

    def motion_after_trip(self) -> dict[str, Any]:
        """What moved after the trip (all zero when nothing did), read once the job ended."""
        if self.trip is None:
            return {}
        commands = list(self.gantry_sim.commands)[self.trip["gantry_commands"] :]
        axis = self.gantry_sim.axis
        braking_m = self.trip["gantry_v_m_s"] ** 2 / (2.0 * axis.amax)
        travel_m = abs(self.gantry_sim.true_position_m - self.trip["gantry_p_m"])
        return {
            "gantry_motion_commands": sum(c in ("MOVE", "HOME") for c in commands),
            "gantry_beyond_braking_m": round(max(0.0, travel_m - braking_m - 1e-4), 6),
            "motor_starts": sum(
                running for _, running in self.nut_sim.motor_log[self.trip["motor_log"] :]
            ),
            "arm_joint_updates": self.arm_moves_after_trip,
        }


# ---- the store, read back ------------------------------------------------------------------------
def _store_view(db: Path) -> dict[str, Any]:
    from rapid.store.store import Store

    with contextlib.closing(Store.open(db, readonly=True)) as store:
        pid = store.plan_ids()[0]
        events = store.events(plan_id=pid)
        final: dict[str, str] = {}
        for p in store.parts(pid):
            final[p.id] = p.state.value
        removed_by: dict[str, list[str]] = {}
        attempted_after_removal: list[str] = []
        for e in events:
            if e.kind == "part.removed" or (
                e.kind == "part.override" and e.data.get("to") == "removed"
            ):
                removed_by.setdefault(e.part_id, []).append(
                    "robot" if e.kind == "part.removed" else "operator"
                )
            elif e.kind == "part.attempt_started" and e.part_id in removed_by:
                attempted_after_removal.append(e.part_id)
        runs = [r.status.value for r in store.runs(pid)]
    return {
        "events": [(e.seq, e.kind, e.part_id, e.data) for e in events],
        "final": {
            pid_: [state, "+".join(removed_by.get(pid_, []))] for pid_, state in final.items()
        },
        "removals": {k: len(v) for k, v in removed_by.items()},
        "attempted_after_removal": attempted_after_removal,
        "runs": runs,
    }


def _job(out: Path, plan_path: Path, cfg: FaultTrialConfig, resume: bool, on_cell=None):
    from rapid.run.job import JobOptions, run_job

    opts = JobOptions(
        out_dir=out,
        plan_path=plan_path,
        strategy=cfg.strategy,
        seed=cfg.seed,
        resume=resume,
        fresh=not resume,
        record=False,
        progress=False,
        title="faults",
        on_cell=on_cell,
    )
    buf = io.StringIO()  # what the operator would see, thread tracebacks included
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        code = run_job(opts)
    return code, buf.getvalue()


def fault_trial(cfg: FaultTrialConfig) -> dict[str, Any]:
    """Run one trial (see the module docstring); returns its figures."""
    spec = CellSpec.default()
    with tempfile.TemporaryDirectory(prefix="rapid-faults-") as tmp:
        out = Path(tmp) / "run"
        plan_path = Path(tmp) / "plan.json"
        from rapid.plan.io import save_plan

        save_plan(small_plan(spec, cfg.parts), plan_path)
        injector = FaultInjector(cfg.kind, cfg.device, cfg.at_s)
        code, text = _job(out, plan_path, cfg, resume=False, on_cell=injector)
        db = out / "rapid.sqlite"
        first = _store_view(db)
        result: dict[str, Any] = {"config": asdict(cfg), "exit_code": code}
        if cfg.kind == REFERENCE:
            result.update(
                final=first["final"],
                active_s={d: [t[0], t[-1]] if t else [] for d, t in injector.active_s.items()},
                runs=first["runs"],
            )
            return result
        paused_lines = [ln for ln in text.splitlines() if ln.startswith("paused:")]
        result.update(
            injected_at_s=injector.injected_at_s,
            paused=code == 3 and first["runs"][-1:] == ["paused"],
            paused_lines=paused_lines,
            traceback="Traceback" in text,
            fault=injector.trip["fault"] if injector.trip else None,
            motion_after_fault=injector.motion_after_trip(),
        )
        code2, text2 = _job(out, plan_path, cfg, resume=True) if code != 0 else (code, "")
        final = _store_view(db)
        n = len(first["events"])
        result.update(
            resume_exit_code=code2,
            records_lost=sum(
                a != b for a, b in zip(first["events"], final["events"][:n], strict=False)
            )
            + max(0, n - len(final["events"])),
            repeated_removals=sum(k - 1 for k in final["removals"].values() if k > 1),
            attempted_after_removal=len(final["attempted_after_removal"]),
            final=final["final"],
            runs=final["runs"],
        )
        return result


# ---- the campaign --------------------------------------------------------------------------------
def plan_trials(
    reference: dict[str, Any],
    *,
    trials: int,
    seed: int,
    kinds: tuple[str, ...] = FAULT_KINDS,
    pack_seed: int = 1,
    parts: int = 3,
    strategy: str = "servo_retry",
) -> list[FaultTrialConfig]:
    """`trials` configs per kind: devices alternate, each moment uniform (seeded) over the cell
    times at which the reference run moved that device."""
    rng = random.Random(seed)
    out = []
    for kind in kinds:
        devices = FAULT_DEVICES[kind]
        for i in range(trials):
            device = devices[i % len(devices)]
            span = reference["active_s"].get(device) or []
            if not span:
                raise ValueError(f"the reference run never moved the {device}")
            at = round(rng.uniform(span[0], span[1]), 3)
            out.append(FaultTrialConfig(kind, device, at, pack_seed, parts, strategy))
    return out


def trial_ok(result: dict[str, Any], reference: dict[str, Any]) -> dict[str, bool]:
    """The checks of one fault trial against the reference."""
    motion = result.get("motion_after_fault") or {}
    fault = result.get("fault") or {}
    lines = result.get("paused_lines", [])
    return {
        "injected": result.get("injected_at_s") is not None,
        "paused_one_message": bool(result.get("paused"))
        and len(lines) == 1
        and bool(fault)
        and fault.get("device", "?") in lines[0]
        and not result.get("traceback"),
        "no_motion_after_fault": bool(motion) and not any(motion.values()),
        "recovered": result.get("resume_exit_code") == 0 and result["final"] == reference["final"],
        "nothing_lost": result.get("records_lost", 1) == 0,
        "no_repeated_removal": result.get("repeated_removals", 1) == 0
        and result.get("attempted_after_removal", 1) == 0,
    }


def summarise(results: list[dict[str, Any]], reference: dict[str, Any]) -> dict[str, dict]:
    """Per kind: faults injected, jobs paused with one message, recovered, records lost,
    repeated removals, motion after a fault (counts over the trials)."""
    rows: dict[str, dict] = {}
    for r in results:
        kind = r["config"]["kind"]
        ok = trial_ok(r, reference)
        row = rows.setdefault(
            kind,
            {
                "trials": 0,
                "injected": 0,
                "paused_one_message": 0,
                "recovered": 0,
                "records_lost": 0,
                "repeated_removals": 0,
                "motion_after_fault": 0,
                "devices": {},
            },
        )
        row["trials"] += 1
        row["injected"] += ok["injected"]
        row["paused_one_message"] += ok["paused_one_message"]
        row["recovered"] += ok["recovered"]
        row["records_lost"] += r.get("records_lost", 0)
        row["repeated_removals"] += r.get("repeated_removals", 0) + r.get(
            "attempted_after_removal", 0
        )
        row["motion_after_fault"] += not ok["no_motion_after_fault"]
        dev = r["config"]["device"]
        row["devices"][dev] = row["devices"].get(dev, 0) + 1
    return rows
