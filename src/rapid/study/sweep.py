"""`rapid study`: success and cover time of removal strategies against the twin's error model and
the skills' parameters, with confidence intervals.

A study is the grid of its swept parameters (`SWEEPABLE`, each `name=v1,v2,...`) x strategies x
pack seeds; every cell of it is one `rapid bench removal` trial (`RemovalTrial`, run by the
campaign runner: workers, Ray, resume). Per strategy and point the table holds the removal rate
over all fasteners of its packs and the mean cover time, each with a 95 % confidence interval from
Student's t over the packs (the pack is the unit: fasteners of one pack share its registration,
hand-eye and arm errors, so they are not independent draws). Outputs in `out_dir`: `study.csv`,
`study.parquet` (when pyarrow is installed), `study.json`, and per swept parameter a plot
`study_<name>.png` (success and cover time against it, one line per strategy, CI bars).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rapid.campaign.runner import Trial
from rapid.errors import ValidationError
from rapid.motion.modes import DEFAULT_MOTION

__all__ = [
    "SWEEPABLE",
    "Study",
    "parse_sweep",
    "study_trials",
    "summarise_study",
    "write_table",
    "plot_study",
]

SWEEPABLE: dict[str, tuple[type, str]] = {
    "hand_eye_deg": (float, "hand-eye rotation error, sigma per axis [deg]"),
    "hand_eye_mm": (float, "hand-eye translation error, sigma per axis [mm]"),
    "arm_error_scale": (float, "arm kinematic error, x the default sigmas (0: exact arm)"),
    "capture_radius_mm": (float, "socket capture radius [mm]"),
    "extension": (str, "extension length: 6in or 2.5in"),
    "servo_gain": (float, "IBVS gain lambda"),
    "max_attempts": (int, "retry policy: attempts per fastener"),
}
"""Parameters a study sweeps: `RemovalTrial` fields, their type and meaning."""


@dataclass(frozen=True)
class Study:
    """strategies x the grid of `sweeps` (name -> values, in order) x packs `seed .. seed+packs-1`;
    motion: the cell's motion mode of every trial (`rapid.motion.modes.MOTION_MODES`)."""

    strategies: tuple[str, ...]
    sweeps: dict[str, tuple]
    packs: int
    seed: int = 0
    step: str = "s02"
    max_parts: int | None = None
    motion: str = DEFAULT_MOTION

    def points(self) -> list[dict]:
        names = list(self.sweeps)
        return [
            dict(zip(names, vals, strict=True)) for vals in itertools.product(*self.sweeps.values())
        ]


def parse_sweep(items: Sequence[str]) -> dict[str, tuple]:
    """`["hand_eye_deg=0,0.5,1"]` -> `{"hand_eye_deg": (0.0, 0.5, 1.0)}` (validated)."""
    out: dict[str, tuple] = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in SWEEPABLE:
            raise ValidationError(
                f"{item!r}: use NAME=V1,V2,... with NAME one of {', '.join(SWEEPABLE)}", "--sweep"
            )
        if name in out:
            raise ValidationError(f"{name} is swept twice", "--sweep")
        kind = SWEEPABLE[name][0]
        vals = []
        for raw in values.split(","):
            raw = raw.strip()
            try:
                vals.append(kind(raw))
            except ValueError:
                raise ValidationError(
                    f"{name}: {raw!r} is not a {kind.__name__}", "--sweep"
                ) from None
        if not vals or any(v == "" for v in vals):
            raise ValidationError(f"{name}: no values", "--sweep")
        out[name] = tuple(vals)
    return out


def _key(strategy: str, point: dict, seed: int) -> str:
    where = ",".join(f"{k}={v}" for k, v in point.items())
    return f"{strategy}/{where}/seed={seed}" if where else f"{strategy}/seed={seed}"


def study_trials(study: Study) -> list[Trial]:
    """The study's trials; a bad value (a negative error, an unknown strategy) is refused here,
    before anything runs, naming the field."""
    from rapid.skills.bench import RemovalTrial, removal_trial

    if study.packs < 1:
        raise ValidationError(f"must be >= 1, got {study.packs}", "--packs")
    out = []
    for strategy in study.strategies:
        for point in study.points():
            for k in range(study.packs):
                cfg = RemovalTrial(
                    strategy,
                    study.seed + k,
                    study.step,
                    study.max_parts,
                    motion=study.motion,
                    **point,
                )
                out.append(Trial(_key(strategy, point, study.seed + k), removal_trial, cfg))
    return out


def _t_interval(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and its 95 % Student's t interval (nan bounds for fewer than 2 values)."""
    from scipy import stats

    m = statistics.fmean(values)
    if len(values) < 2:
        return m, math.nan, math.nan
    half = stats.t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return m, m - half, m + half


def summarise_study(study: Study, records) -> list[dict]:
    """One row per strategy and point, from the campaign's records (in the trials' order)."""
    by_key = {r.key: r for r in records}
    rows = []
    for strategy in study.strategies:
        for point in study.points():
            keys = [_key(strategy, point, study.seed + k) for k in range(study.packs)]
            recs = [by_key[k] for k in keys if k in by_key]
            res = [r.result for r in recs if r.ok]
            row: dict = {"strategy": strategy, **point, "packs": len(res)}
            row["failed_trials"] = sum(not r.ok for r in recs)
            if res:
                n = sum(r["n"] for r in res)
                removed = sum(r["removed"] for r in res)
                rates = [r["removed"] / r["n"] for r in res if r["n"]]
                _, lo, hi = _t_interval(rates)
                cover, clo, chi = _t_interval([r["sim_s"] / 60 for r in res])
                row.update(
                    fasteners=n,
                    removed=removed,
                    success_rate=round(removed / n, 4) if n else math.nan,
                    success_ci_low=round(max(lo, 0.0), 4) if math.isfinite(lo) else math.nan,
                    success_ci_high=round(min(hi, 1.0), 4) if math.isfinite(hi) else math.nan,
                    cover_min=round(cover, 3),
                    cover_ci_low=round(clo, 3) if math.isfinite(clo) else math.nan,
                    cover_ci_high=round(chi, 3) if math.isfinite(chi) else math.nan,
                    attempts=sum(r["attempts"] for r in res),
                    false_success=sum(r["false_success"] for r in res),
                )
            rows.append(row)
    return rows


def _columns(rows: Sequence[dict]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    return cols


def write_table(rows: Sequence[dict], out_dir: Path) -> list[Path]:
    """study.csv, study.json and (with pyarrow) study.parquet in `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cols = _columns(rows)
    written = []
    with (out_dir / "study.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    written.append(out_dir / "study.csv")
    (out_dir / "study.json").write_text(json.dumps(list(rows), indent=2))
    written.append(out_dir / "study.json")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows])
    pq.write_table(table, out_dir / "study.parquet")
    written.append(out_dir / "study.parquet")
    return written


def plot_study(study: Study, rows: Sequence[dict], out_dir: Path) -> list[Path]:
    """Per swept parameter: success [%] and cover time [min] against it, a line per strategy
    (and per value of the other swept parameters), 95 % CI bars. Needs matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ValidationError(
            "plots need matplotlib: pip install 'rapid-disassembly[agent]' (or --no-plots)",
            "--plots",
        ) from exc
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in study.sweeps:
        others = [o for o in study.sweeps if o != name]
        fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2))
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            if "success_rate" not in r:
                continue
            groups.setdefault((r["strategy"], *(r[o] for o in others)), []).append(r)
        for gkey, grow in groups.items():
            label = gkey[0] + "".join(f", {o}={v}" for o, v in zip(others, gkey[1:], strict=True))
            xs = [r[name] for r in grow]
            numeric = all(isinstance(x, int | float) for x in xs)
            x_plot = xs if numeric else list(range(len(xs)))
            s = [100 * r["success_rate"] for r in grow]
            s_err = _err(grow, "success_rate", "success_ci_low", "success_ci_high", 100)
            t = [r["cover_min"] for r in grow]
            t_err = _err(grow, "cover_min", "cover_ci_low", "cover_ci_high", 1)
            ax_s.errorbar(x_plot, s, yerr=s_err, marker="o", capsize=3, label=label)
            ax_t.errorbar(x_plot, t, yerr=t_err, marker="o", capsize=3, label=label)
            if not numeric:
                for ax in (ax_s, ax_t):
                    ax.set_xticks(x_plot, [str(x) for x in xs])
        desc = SWEEPABLE[name][1]
        ax_s.set(xlabel=desc, ylabel="fasteners removed [%]", title="success (95 % CI over packs)")
        ax_t.set(xlabel=desc, ylabel="cover time [min, simulated]", title="cover time (95 % CI)")
        for ax in (ax_s, ax_t):
            ax.grid(alpha=0.3)
        ax_s.legend(fontsize=8)
        fig.suptitle(f"rapid study: {study.packs} packs per point, seeds {study.seed}..")
        fig.tight_layout()
        path = out_dir / f"study_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _err(rows, mid: str, lo: str, hi: str, scale: float):
    low = [scale * max(r[mid] - r[lo], 0.0) if math.isfinite(r[lo]) else 0.0 for r in rows]
    high = [scale * max(r[hi] - r[mid], 0.0) if math.isfinite(r[hi]) else 0.0 for r in rows]
    return [low, high]
