"""`rapid bench removal`: single-shot success and cover time per strategy on the twin.

For each strategy and trial a fresh twin pack (seed `seed + trial`) and a fresh store: taught-in
poses are taught first (not timed), vision-based strategies scan the cover (timed); then the 68
cover fasteners of step s02 are removed in TSP order. Time is the cell's simulated time (planned
trajectory durations, force-mode approach, unscrewing, camera frames), never wall clock.
Success = removed by the robot with evidence. `false_attempts` = attempts at fasteners that are not
on the pack (ground truth, read by the benchmark only); `duplicates` = attempts at a part after its
confirmed removal. Rows: `{"strategy", "trials", "success_rate", "cover_min", "false_attempts"}`.

Each (strategy, pack seed) is one trial of a campaign (`rapid.campaign`): `removal_trial` is a pure
function of its `RemovalTrial` config, so the trials run serial, in local processes or on Ray with
the same rows. The config also carries the twin's error model and the skills' parameters that
`rapid study` sweeps (None: the cell's default).
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rapid.motion.modes import DEFAULT_MOTION, MOTION_MODES

__all__ = [
    "run_bench",
    "BENCH_STRATEGIES",
    "WALL_CLOCK_FIELDS",
    "RemovalTrial",
    "removal_trial",
    "removal_trials",
    "summarise_removal",
]

BENCH_STRATEGIES = ("taught", "taught_2.5in", "vision", "servo", "servo_retry")

WALL_CLOCK_FIELDS = ("plan_ms", "plan_ms_per_fastener", "plan_cpu_ms_per_fastener", "audit_wall_s")
"""The fields of a trial's result measured where it ran (planning's wall and CPU time, the
audit's wall time): the rest of a result is a pure function of the trial's config and seed,
the same serial, in processes and on Ray."""


@dataclass(frozen=True)
class RemovalTrial:
    """One removal trial: a strategy on the pack of `seed`. The fields after `max_parts` change
    the twin or the skills (None: as the cell is by default):

    hand_eye_deg / hand_eye_mm: sigma per axis of the true camera mount's rotation [deg] and
    translation [mm] against the spec's; arm_error_scale: multiplies every sigma of the arm's
    kinematic error (`ArmErrorConfig`; 0: the arm is exactly the spec's); capture_radius_mm: the
    lateral error within which the socket seats (sets the extension's play); extension: "6in" or
    "2.5in" (taught_2.5in implies "2.5in"); servo_gain: the IBVS gain lambda; max_attempts: the
    retry policy's attempts per part. motion: the cell's motion mode ("direct" or "planned",
    `rapid.skills.cell`); audit: record every executed motion and check it in the collision
    model (`collisions`); split_gantry: planned transfers in gantry-only and arm-only phases
    (the real cell), False coordinated (a measurement of what the split costs)."""

    strategy: str
    seed: int
    step: str = "s02"
    max_parts: int | None = None
    hand_eye_deg: float | None = None
    hand_eye_mm: float | None = None
    arm_error_scale: float | None = None
    capture_radius_mm: float | None = None
    extension: str | None = None
    servo_gain: float | None = None
    max_attempts: int | None = None
    motion: str = DEFAULT_MOTION
    audit: bool = False
    split_gantry: bool = True

    def __post_init__(self) -> None:
        from rapid.errors import ValidationError

        if self.strategy not in BENCH_STRATEGIES:
            raise ValidationError(
                f"unknown strategy {self.strategy!r}; use {BENCH_STRATEGIES}", "strategy"
            )
        for name in (
            "hand_eye_deg",
            "hand_eye_mm",
            "arm_error_scale",
            "capture_radius_mm",
            "servo_gain",
        ):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValidationError(f"must be a finite number >= 0, got {v!r}", name)
        if self.motion not in MOTION_MODES:
            raise ValidationError(f"must be one of {MOTION_MODES}, got {self.motion!r}", "motion")
        if self.extension not in (None, "6in", "2.5in"):
            raise ValidationError(f"must be '6in' or '2.5in', got {self.extension!r}", "extension")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise ValidationError(f"must be >= 1, got {self.max_attempts}", "max_attempts")
        if self.max_parts is not None and self.max_parts < 1:
            raise ValidationError(f"must be >= 1, got {self.max_parts}", "max_parts")
        from pydantic import ValidationError as ModelError

        try:  # the twin's own bounds (e.g. a hand-eye sigma of at most 0.05 rad)
            _world_config(self)
        except ModelError as exc:
            err = exc.errors()[0]
            raise ValidationError(
                f"{err['msg']} (the twin's bound on {err['loc'][0]})",
                "hand_eye_deg, hand_eye_mm or arm_error_scale",
            ) from None


def _spec_for(cfg: RemovalTrial):
    from rapid.cell.spec import CellSpec

    spec = CellSpec.default()
    extension = "2.5in" if cfg.strategy == "taught_2.5in" else cfg.extension
    if extension is not None and extension != spec.tool.extension:
        spec = spec.model_copy(
            update={"tool": spec.tool.model_copy(update={"extension": extension})}
        )
    return spec


def _world_config(cfg: RemovalTrial):
    """The twin's error model: the cell's default with the trial's overrides (None: default)."""
    if cfg.hand_eye_deg is None and cfg.hand_eye_mm is None and cfg.arm_error_scale is None:
        return None
    from rapid.run.twin_cell import _default_config
    from rapid.twin.kinematic_error import ArmErrorConfig

    base = _default_config()
    update: dict = {}
    if cfg.hand_eye_deg is not None:
        update["hand_eye_sigma_rad"] = math.radians(cfg.hand_eye_deg)
    if cfg.hand_eye_mm is not None:
        update["hand_eye_sigma_m"] = cfg.hand_eye_mm / 1000.0
    if cfg.arm_error_scale is not None:
        d = ArmErrorConfig()
        update["arm_error"] = (
            None
            if cfg.arm_error_scale == 0
            else ArmErrorConfig(**{k: v * cfg.arm_error_scale for k, v in d.model_dump().items()})
        )
    return type(base).model_validate(
        {**base.model_dump(), **update}
    )  # validated, unlike model_copy


def _engagement(cfg: RemovalTrial, spec):
    if cfg.capture_radius_mm is None:
        return None
    from rapid.errors import ValidationError
    from rapid.twin.engagement import EngagementParams

    base = EngagementParams()
    play = (cfg.capture_radius_mm / 1000.0 - base.socket_lead_in_m) / spec.tool.extension_length_m
    if play < 0:
        raise ValidationError(
            f"{cfg.capture_radius_mm} mm is below the socket's lead-in "
            f"({base.socket_lead_in_m * 1000} mm)",
            "capture_radius_mm",
        )
    return dataclasses.replace(base, extension_play_rad=play)


def _tune_skills(session, cfg: RemovalTrial) -> None:
    """The skills' parameters of the trial (the only place the bench sets them)."""
    if cfg.servo_gain is None and cfg.max_attempts is None:
        return
    skills = session.skills()
    if cfg.servo_gain is not None:
        skills.servo_params = dataclasses.replace(skills.servo_params, gain=cfg.servo_gain)
    if cfg.max_attempts is not None:
        skills.retry = dataclasses.replace(skills.retry, max_attempts=cfg.max_attempts)


def removal_trial(cfg: RemovalTrial) -> dict:
    """Run one trial (a fresh twin pack and store); its result is a function of `cfg` only."""
    from rapid.plan.templates import ioniq5
    from rapid.run.twin_cell import build_twin_cell
    from rapid.skills.operator import ScriptedOperator
    from rapid.skills.results import Strategy
    from rapid.skills.session import CellSession
    from rapid.store.store import Store
    from rapid.twin.teach import teach_twin
    from rapid.twin.world import PartState

    spec = _spec_for(cfg)
    strat = Strategy("taught" if cfg.strategy.startswith("taught") else cfg.strategy)
    step, seed = cfg.step, cfg.seed
    with tempfile.TemporaryDirectory() as d:
        store = Store.open(Path(d) / "bench.sqlite", synchronous="NORMAL")
        store.import_plan(ioniq5(spec), actor="bench")
        pid = store.plan_ids()[0]
        cell = build_twin_cell(
            spec,
            store.export_plan(pid),
            seed=seed,
            with_camera=True,
            world_config=_world_config(cfg),
            engagement=_engagement(cfg, spec),
        )
        world = cell.extras["world"]
        cell.motion_mode = cfg.motion
        cell.split_gantry = cfg.split_gantry
        absent = {k for k, p in world.ground_truth().parts.items() if p.state == PartState.MISSING}
        arm = None
        if cfg.audit:
            from rapid.motion.audit import AuditingArm, audit_figures
            from rapid.run.audit_bench import twin_part_geoms

            parts_before = twin_part_geoms(world)
            arm = cell.arm = AuditingArm(cell.arm)
        s = CellSession(
            spec, store, cell, operator=ScriptedOperator(), plan_id=pid, owns_store=True
        )
        with s:
            _tune_skills(s, cfg)
            ids = [p.id for p in s.list_parts(step=step) if p.kind in ("screw", "nut", "bolt")]
            ids = ids[: cfg.max_parts] if cfg.max_parts else ids
            if strat == Strategy.TAUGHT:
                teach_twin(s, ids, seed=seed)
                if cfg.motion == "planned":  # from home: a planned transfer never leaves a head
                    cell.move_to_joints(spec.q_home())
            if arm is not None:
                arm.motions.clear()  # teaching is not part of the run
            t0 = cell.clock.now()
            split0 = cell.clock.snapshot()
            stats = cell.motion_stats
            n_plans0 = len(stats.plan_s)
            time0 = dict(stats.time_s)
            split_s0, coord_s0 = stats.split_s, stats.coordinated_s
            if strat != Strategy.TAUGHT:
                s.scan(step=step)
            s.run_id = store.start_run(pid, actor="bench")
            outs = s.remove_parts(ids, strat)
            sim = cell.clock.now() - t0
            split1 = cell.clock.snapshot()
            motion = _motion_figures(
                s, cell, ids, split0, split1, n_plans0, time0, split_s0, coord_s0
            )
            if arm is not None:
                motion.update(
                    audit_figures(
                        spec, arm.motions, cover=cell.cover_shape or True, parts=parts_before
                    )
                )
            ev = store.events(plan_id=pid)
            starts = [e.part_id for e in ev if e.kind == "part.attempt_started"]
            removed_at = {e.part_id: e.seq for e in ev if e.kind == "part.removed"}
            dup = sum(
                1
                for e in ev
                if e.kind == "part.attempt_started"
                and e.part_id in removed_at
                and e.seq > removed_at[e.part_id]
            )
            gt = world.ground_truth().parts
            truth_gone = sum(1 for i in ids if gt[i].state == PartState.REMOVED)
            false_success = sum(1 for o in outs if o.removed and gt[o.part_id].present)
            failures = {
                o.part_id: [a.signature.value for a in o.attempts] for o in outs if not o.removed
            }
            return {
                "n": len(ids),
                "removed": sum(o.removed for o in outs),
                "first_try": sum(o.removed and o.n_attempts == 1 for o in outs),
                "attempts": len(starts),
                "false_attempts": sum(1 for p in starts if p in absent),
                "duplicates": dup,
                "truth_removed": truth_gone,
                "false_success": false_success,
                "failures": failures,
                # simulated cell time to the ms, reproducible: the twin's cell drives the arm's
                # force-mode follower from the simulated clock (`TwinArm.follow_contact`), so the
                # same trial gives the same cover time serial, in processes and on Ray
                # (docs/BENCHMARKS.md, "Scaling")
                "sim_s": round(sim, 3),
                **motion,
            }


def _motion_figures(s, cell, ids, split0, split1, n_plans0, time0, split_s0, coord_s0) -> dict:
    """Where the run's time went (the clock's categories, the motions by purpose), the wall
    time of motion planning (per planned motion, per fastener) and the gantry split's cost."""
    stats = cell.motion_stats
    plans = stats.plan_s[n_plans0:]
    per_part = stats.by_part
    by_part = [per_part[i] for i in ids if i in per_part]

    def spent(key: str) -> float:
        return split1.get(key, 0.0) - split0.get(key, 0.0)

    return {
        "motion_s": round(spent("motion"), 3),
        "unscrew_s": round(spent("unscrew"), 3),
        "camera_s": round(spent("camera"), 3),
        "motion_by_purpose_s": {
            k: round(v - time0.get(k, 0.0), 3) for k, v in sorted(stats.time_s.items())
        },
        "plan_ms": [round(1000 * p, 3) for p in plans],
        "plan_ms_per_fastener": [round(1000 * p, 3) for p in by_part],
        "plan_cpu_ms_per_fastener": [
            round(1000 * stats.by_part_cpu[i], 3) for i in ids if i in stats.by_part_cpu
        ],
        "split_s": round(stats.split_s - split_s0, 3),
        "coordinated_s": round(stats.coordinated_s - coord_s0, 3),
    }


def _count(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out


def removal_trials(
    strategies: Sequence[str],
    trials: int,
    seed: int,
    *,
    step: str = "s02",
    max_parts: int | None = None,
    **tuning,
):
    """The campaign's trials: every strategy on the packs `seed .. seed + trials - 1`."""
    from rapid.campaign import Trial

    out = []
    for strat in strategies:
        for k in range(trials):
            cfg = RemovalTrial(strat, seed + k, step, max_parts, **tuning)
            out.append(Trial(f"{strat}/seed={seed + k}", removal_trial, cfg))
    return out


def summarise_removal(strategy: str, res: Sequence[dict]) -> dict:
    """One table row from a strategy's trial results (in trial order)."""
    n = sum(r["n"] for r in res)
    if not res or n == 0:
        return {"strategy": strategy, "trials": 0}
    return {
        "strategy": strategy,
        "trials": n,
        "success_rate": round(sum(r["removed"] for r in res) / n, 4),
        "first_try_rate": round(sum(r["first_try"] for r in res) / n, 4),
        "cover_min": round(statistics.mean(r["sim_s"] for r in res) / 60, 2),
        "cover_min_median": round(statistics.median(r["sim_s"] for r in res) / 60, 2),
        "false_attempts": sum(r["false_attempts"] for r in res),
        "duplicates": sum(r["duplicates"] for r in res),
        "attempts": sum(r["attempts"] for r in res),
        "truth_agrees": all(r["truth_removed"] == r["removed"] for r in res),
        "false_success": sum(r["false_success"] for r in res),
        "failure_signatures": _count(
            sig for r in res for f in r["failures"].values() for sig in f[-1:]
        ),
        **_motion_row(res),
    }


def _motion_row(res: Sequence[dict]) -> dict:
    """The motion columns of a row: collisions (executed samples, 5 mm apart, in collision or
    inside the margin; the allowed contacts counted apart), the median wall time per planned
    motion and per fastener, the time split (means per trial [min]) and the gantry split's
    cost against coordinated moves (mean per trial [min])."""
    if not res or "motion_s" not in res[0]:
        return {}
    out: dict = {}
    if all("collisions" in r for r in res):
        out["collisions"] = sum(r["collisions"] for r in res)
        out["allowed_samples"] = sum(r["allowed_samples"] for r in res)
        out["allowed_approach"] = sum(r.get("allowed_approach", 0) for r in res)
        out["audited_samples"] = sum(r["audited_samples"] for r in res)
        pairs: dict[str, int] = {}
        for r in res:
            for k, v in r["collision_pairs"].items():
                pairs[k] = pairs.get(k, 0) + v
        out["collision_pairs"] = pairs
    plans = [p for r in res for p in r["plan_ms"]]
    per_fastener = [p for r in res for p in r["plan_ms_per_fastener"]]
    out["plan_ms_median"] = round(statistics.median(plans), 2) if plans else None
    out["plan_ms_per_fastener_median"] = (
        round(statistics.median(per_fastener), 2) if per_fastener else None
    )
    cpu = [p for r in res for p in r.get("plan_cpu_ms_per_fastener", [])]
    out["plan_cpu_ms_per_fastener_median"] = round(statistics.median(cpu), 2) if cpu else None
    for key in ("motion", "unscrew", "camera"):
        out[f"{key}_min"] = round(statistics.mean(r[f"{key}_s"] for r in res) / 60, 2)
    out["split_min"] = round(statistics.mean(r["split_s"] for r in res) / 60, 2)
    out["coordinated_min"] = round(statistics.mean(r["coordinated_s"] for r in res) / 60, 2)
    purposes: dict[str, float] = {}
    for r in res:
        for k, v in r["motion_by_purpose_s"].items():
            purposes[k] = purposes.get(k, 0.0) + v / len(res) / 60
    out["motion_by_purpose_min"] = {k: round(v, 2) for k, v in sorted(purposes.items())}
    return out


def run_bench(
    strategies: list[str],
    trials: int,
    seed: int,
    *,
    step: str = "s02",
    max_parts: int | None = None,
    json_path: str | None = None,
    campaign: dict | None = None,
    **tuning,
) -> list[dict]:
    """Run the bench; `campaign`: `rapid.campaign.run_campaign` keyword arguments (workers, ray,
    results_path, ...; default: serial in this process, nothing on disk); `tuning`: the trials'
    further `RemovalTrial` fields (split_gantry, audit, ...)."""
    from rich.console import Console
    from rich.table import Table

    from rapid.campaign import run_campaign

    con = Console()
    con.print(
        f"rapid bench removal: strategies {','.join(strategies)}, trials {trials}, "
        f"seed {seed}, step {step}; simulated cell time"
    )
    plan = removal_trials(strategies, trials, seed, step=step, max_parts=max_parts, **tuning)

    def show(rec, trial) -> None:
        cfg = trial.config
        if not rec.ok:
            con.print(f"  {cfg.strategy} seed {cfg.seed}: FAILED {rec.error.splitlines()[0]}")
            return
        r = rec.result
        con.print(
            f"  {cfg.strategy} seed {cfg.seed}: {r['removed']}/{r['n']} removed "
            f"({r['first_try']} first try), {r['sim_s'] / 60:.1f} min simulated, "
            f"wall {rec.wall_s:.0f} s; not removed: {r['failures']}"
            + (
                f"; collisions {r['collisions']} of {r['audited_samples']} samples"
                if "collisions" in r
                else ""
            )
            + (
                f"; motion {r['motion_s'] / 60:.2f} / unscrew {r['unscrew_s'] / 60:.2f} / "
                f"camera {r['camera_s'] / 60:.2f} min"
                if "motion_s" in r
                else ""
            )
        )

    opts = {"workers": 1, "progress": False, **(campaign or {})}
    done = run_campaign(plan, console=con, on_record=show, **{"label": "removal", **opts})
    con.print(
        f"campaign: {len(done.executed)} of {len(plan)} trials run on {done.backend} "
        f"({done.workers} workers) in {done.wall_s:.1f} s wall"
        + (f"; results in {done.results_path}" if done.results_path else "")
    )
    by_key = done.by_key()
    rows = []
    for strat in strategies:
        res = [
            by_key[t.key].result for t in plan if t.config.strategy == strat and by_key[t.key].ok
        ]
        rows.append(summarise_removal(strat, res))
    t = Table(title=f"fastener removal, step {step} (seed {seed})")
    for c in (
        "strategy",
        "trials",
        "success %",
        "first try %",
        "cover min",
        "attempts",
        "false att.",
        "dupl.",
        "truth agrees",
        "collisions",
        "plan ms",
        "motion / unscrew / camera min",
    ):
        t.add_column(c)
    for r in rows:
        if not r["trials"]:
            t.add_row(r["strategy"], "0", *["-"] * 10)
            continue
        t.add_row(
            r["strategy"],
            str(r["trials"]),
            f"{100 * r['success_rate']:.2f}",
            f"{100 * r['first_try_rate']:.2f}",
            f"{r['cover_min']:.2f}",
            str(r["attempts"]),
            str(r["false_attempts"]),
            str(r["duplicates"]),
            str(r["truth_agrees"]),
            str(r.get("collisions", "-")),
            str(r.get("plan_ms_median", "-")),
            f"{r['motion_min']:.2f} / {r['unscrew_min']:.2f} / {r['camera_min']:.2f}"
            if "motion_min" in r
            else "-",
        )
    con.print(t)
    if done.failures:
        con.print(
            f"[red]{len(done.failures)} trial(s) failed[/red]: "
            + ", ".join(f.key for f in done.failures)
        )
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=2))
    return rows
