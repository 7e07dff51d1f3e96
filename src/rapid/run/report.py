"""The job's report: every run of the plan in the store, not just the last one.

A job interrupted and resumed (`--resume`) is one job: its removals (robot / operator), its
simulated cell time and its attempts are summed over every run of the plan, and each run is listed
with its own figures. The per-part outcome comes from the store's state and event log, so the
report of a resumed job matches an uninterrupted one's. Writes `report.json` (with per-step
details), `report.md` and `cover_map.png`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rapid.cell.spec import CellSpec
from rapid.plan.models import Plan

__all__ = [
    "JobReport",
    "job_outcomes",
    "write_report",
    "cover_map_png",
    "COLOURS",
    "audit_motions",
    "motion_figures",
]

COLOURS = {
    "robot": (46, 160, 67),
    "robot_retry": (170, 200, 40),
    "operator": (40, 110, 220),
    "failed": (210, 40, 40),
    "pending": (150, 150, 150),
}


@dataclass
class JobReport:
    """The whole job's figures (see the module docstring); `plan`: as stored after the run;
    `lines`: the Markdown report."""

    doc: dict[str, Any]
    plan: Plan
    lines: list[str] = field(default_factory=list)
    left: list[str] = field(default_factory=list)


def audit_motions(cell) -> bool:
    """On a twin cell, record every motion its arm executes (`AuditingArm`) with the pack's
    fasteners at their poses now as the audit's obstacles; the report then counts `collisions`.
    Returns whether it did (a real cell has no ground truth to place the parts from)."""
    world = cell.extras.get("world")
    if world is None:
        return False
    from rapid.motion.audit import AuditingArm
    from rapid.run.audit_bench import twin_part_geoms

    cell.extras["audit_parts"] = twin_part_geoms(world)
    cell.arm = cell.extras["audit_arm"] = AuditingArm(cell.arm)
    return True


def motion_figures(spec: CellSpec, cell, clock_breakdown: dict[str, float]) -> dict[str, Any]:
    """The run's motion figures: the time split [min] (motion, unscrew, camera; motion by
    purpose), the wall time of planning (median per planned motion and per part [ms]), what the
    gantry-only / arm-only split costs against coordinated moves [min], and, when the arm was
    audited, `collisions`: executed samples (at most 5 mm of robot motion apart) in collision or
    within the 5 mm margin, the socket on its seated fastener in force mode allowed and counted
    apart."""
    from rapid.motion.audit import AuditingArm, audit_figures

    stats = cell.motion_stats.as_json()
    out: dict[str, Any] = {
        f"{k}_min": round(clock_breakdown.get(k, 0.0) / 60, 2)
        for k in ("motion", "unscrew", "camera")
    }
    out["mode"] = getattr(cell, "motion_mode", "direct")
    if out["mode"] != "planned":  # nothing was planned: no planning figures, not zeros
        stats.update(plan_ms_per_part_median=None, plan_cpu_ms_per_part_median=None)
    out["motion_by_purpose_min"] = {k: round(v / 60, 2) for k, v in stats["time_s"].items()}
    out["plan_ms_median"] = stats["plan_ms_median"]
    out["plan_ms_per_part_median"] = stats["plan_ms_per_part_median"]
    out["plan_cpu_ms_per_part_median"] = stats["plan_cpu_ms_per_part_median"]
    out["planned_motions"] = stats["planned"]
    out["split_min"] = round(stats["split_s"] / 60, 2)
    out["coordinated_min"] = round(stats["coordinated_s"] / 60, 2)
    out["routes"] = stats["routes"]
    arm = cell.extras.get("audit_arm")  # other wrappers (the run recorder) may sit on top
    if isinstance(arm, AuditingArm):
        out.update(
            audit_figures(
                spec,
                arm.motions,
                cover=cell.cover_shape or True,
                parts=cell.extras.get("audit_parts"),
            )
        )
    return out


def _motion_lines(motion: dict[str, Any] | None) -> list[str]:
    if motion is None:
        return []
    time = (
        f"- time: motion {motion['motion_min']:.2f} min, unscrewing {motion['unscrew_min']:.2f}"
        f" min, camera {motion['camera_min']:.2f} min"
    )
    if motion.get("mode") != "planned":
        lines = [f"{time}; direct joint moves, not collision-checked (`--motion planned`)"]
    else:
        lines = [
            f"{time}; transfers in gantry-only / arm-only phases {motion['split_min']:.2f} min "
            f"(coordinated: {motion['coordinated_min']:.2f})",
            f"- motion planning: {motion['plan_ms_median']} ms per planned motion, "
            f"{motion['plan_ms_per_part_median']} ms per fastener (medians, wall; CPU "
            f"{motion['plan_cpu_ms_per_part_median']} ms per fastener)",
        ]
    if "collisions" in motion:
        lines.append(
            f"- collisions: {motion['collisions']} of {motion['audited_samples']} executed "
            f"samples ({motion['audited_motions']} motions, 5 mm apart, margin 5 mm); allowed: "
            f"{motion['allowed_samples']} samples of the socket on its seated fastener in force "
            f"mode, {motion.get('allowed_approach', 0)} of an approach within the margin of the "
            "fastener its descent then seats on"
        )
    return lines


def job_outcomes(store, plan_id: str) -> dict[str, str]:
    """Who removed each removed part of the plan: `robot` (first attempt), `robot_retry` (after
    more attempts) or `operator` (an override to removed), from the event log."""
    attempts: dict[str, int] = {}
    who: dict[str, str] = {}
    for e in store.events(plan_id=plan_id, kind="part."):
        if e.kind == "part.attempt_started":
            attempts[e.part_id] = attempts.get(e.part_id, 0) + 1
        elif e.kind == "part.removed":
            who[e.part_id] = "robot" if attempts.get(e.part_id, 0) <= 1 else "robot_retry"
        elif e.kind == "part.override" and e.data.get("to") == "removed":
            who[e.part_id] = "operator"
    return who


def cover_map_png(
    spec: CellSpec, store, plan_id: str, steps: list[str], path: Path, who: dict[str, str]
) -> Path:
    """A top view of the pack (battery frame) with each fastener coloured by its outcome."""
    from PIL import Image, ImageDraw

    length, width, _ = spec.battery.size_m
    scale = 500.0
    pad = 30
    img = Image.new(
        "RGB", (int(length * scale) + 2 * pad, int(width * scale) + 2 * pad + 40), "white"
    )
    d = ImageDraw.Draw(img)
    d.rectangle(
        [pad, pad, pad + length * scale, pad + width * scale],
        outline=(60, 60, 60),
        width=3,
        fill=(35, 35, 38),
    )
    for k, st in enumerate(steps):
        for p in store.parts(plan_id, step=st):
            if p.pose is None or not p.part.is_fastener:
                continue
            key = who.get(p.id)
            if key is None:
                key = "failed" if p.state.value in ("failed", "needs_human") else "pending"
            x = pad + (p.pose.position.x + length / 2) * scale
            y = pad + (width / 2 - p.pose.position.y) * scale
            r = 7 if k == 0 else 5
            d.ellipse([x - r, y - r, x + r, y + r], fill=COLOURS[key], outline="white")
    x0 = pad
    for name, c in COLOURS.items():
        d.rectangle([x0, img.height - 30, x0 + 14, img.height - 16], fill=c)
        d.text((x0 + 18, img.height - 30), name.replace("_", " "), fill="black")
        x0 += 130
    img.save(path)
    return path


def _step_details(store, plan: Plan, steps: list[str], who: dict[str, str]) -> list[dict]:
    plan_id = plan.id
    out = []
    for st in plan.steps:
        if st.id not in steps:
            continue
        parts = store.parts(plan_id, step=st.id)
        fasteners = [p for p in parts if p.part.is_fastener]
        robot = [p.id for p in fasteners if who.get(p.id, "").startswith("robot")]
        operator = [p.id for p in fasteners if who.get(p.id) == "operator"]
        out.append(
            {
                "id": st.id,
                "name": st.name,
                "actor": st.actor.value,
                "parts": len(parts),
                "fasteners": len(fasteners),
                "removed_by_robot": robot,
                "removed_by_robot_first_try": sum(who.get(p) == "robot" for p in robot),
                "removed_by_operator": operator,
                "not_removed": [p.id for p in fasteners if p.state.value != "removed"],
                "states": {
                    s: sum(p.state.value == s for p in parts)
                    for s in {p.state.value for p in parts}
                },
                "attempts": sum(p.attempts for p in fasteners),
                "manual_time_s": st.manual_time_s,
            }
        )
    return out


def write_report(
    out_dir: Path,
    *,
    spec: CellSpec,
    store,
    plan_id: str,
    steps: list[str],
    seed: int,
    title: str,
    run_report,
    clock_breakdown: dict[str, float],
    wall_time_s: float,
    cell=None,
) -> JobReport:
    """Write `report.json`, `report.md` and `cover_map.png` for the whole job into `out_dir`;
    with the `cell` of this run, its motion figures too (`motion_figures`: collisions when its
    arm was audited, `audit_motions`; planning time; time split)."""
    who = job_outcomes(store, plan_id)
    plan = store.export_plan(plan_id)
    details = _step_details(store, plan, steps, who)
    runs = store.run_summaries(plan_id)
    manual = sum((st.manual_time_s or 0.0) for st in plan.steps if st.id in steps)
    total = sum(d["fasteners"] for d in details)
    robot = sum(len(d["removed_by_robot"]) for d in details)
    operator = sum(len(d["removed_by_operator"]) for d in details)
    left = [pid for d in details for pid in d["not_removed"]]
    failed = sum(d["states"].get("failed", 0) + d["states"].get("needs_human", 0) for d in details)
    sim_s = sum(r.sim_time_s or 0.0 for r in runs)
    doc: dict[str, Any] = {
        "title": title,
        "plan_id": plan_id,
        "seed": seed,
        "step_ids": list(steps),
        "fasteners": total,
        "removed_by_robot": robot,
        "removed_by_operator": operator,
        "handed_to_operator": operator,
        "failed": failed,
        "not_removed": left,
        "sim_cell_time_min": round(sim_s / 60, 2),
        "table1_manual_time_min": round(manual / 60, 2),
        "table1_manual_person_min": round(2 * manual / 60, 2),
        "steps": details,
        "runs": [
            {
                "run_id": r.run_id,
                "status": str(r.status),
                "started_at": r.started_at,
                "ended_at": r.ended_at,
                "sim_time_min": round((r.sim_time_s or 0.0) / 60, 2),
                "removed_by_robot": r.removed_by_robot,
                "removed_by_operator": r.removed_by_operator,
                "attempts": r.attempts,
            }
            for r in runs
        ],
        "last_run": run_report.as_dict(),
        "clock_breakdown_s": {k: round(v, 1) for k, v in clock_breakdown.items()},
        "wall_time_s": round(wall_time_s, 1),
    }
    motion = motion_figures(spec, cell, clock_breakdown) if cell is not None else None
    if motion is not None:
        doc["motion"] = motion
    (out_dir / "report.json").write_text(json.dumps(doc, indent=2, default=str))
    png = cover_map_png(spec, store, plan_id, list(steps), out_dir / "cover_map.png", who)
    lines = [
        f"# RAPID {title} report (plan {plan_id}, seed {seed})",
        "",
        f"- fasteners in steps {', '.join(steps)}: {total}",
        f"- removed by the robot (evidence: current profile + post-check): {robot}",
        f"- handed to the operator (and confirmed removed by hand): {operator}",
        f"- failed / left: {failed} / {len(left)}",
        f"- simulated cell time: {sim_s / 60:.1f} min over {len(runs)} run(s) "
        f"(Table I, two workers: {manual / 60:.1f} min, {2 * manual / 60:.1f} person-min)",
        f"- store and event log: {store.path}; cover map: {png}",
        *_motion_lines(motion),
        "",
        "| run | status | robot | operator | attempts | sim min |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    lines += [
        f"| {r.run_id} | {r.status} | {r.removed_by_robot} | {r.removed_by_operator} | "
        f"{r.attempts} | {(r.sim_time_s or 0.0) / 60:.1f} |"
        for r in runs
    ]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    return JobReport(doc=doc, plan=plan, lines=lines, left=left)
