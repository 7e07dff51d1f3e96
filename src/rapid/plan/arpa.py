"""The research system's two JSON formats (correlllab/arpa_ws), in and out.

- parts list: `{"Nut_0": [x, y, z], ...}`
- inventory in progress: `{"Nut_0": {"location": [x, y, z], "is_removed": true}, ...}`

Keys are `<Label>_<n>` (the label is the detector's class, e.g. `Screw Hole_4`); positions are
metres in that robot's frame, here called `arpa`. `T_battery_arpa` maps them into our `battery`
frame: `p_battery = T_battery_arpa @ p_arpa`. For the research cell's own scan that transform is
`research_cell_transform()`, fitted once from the packaged scan by `fit_transform` (the pack's long
axis along x, the centre of the fastener footprint at the origin, the cover flange at the pack's
height `spec.battery.size_m[2]`); see docs/plan.md.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Literal

import numpy as np

from rapid.errors import PlanError
from rapid.geometry import Pose, invert
from rapid.plan.models import Part, PartKind, PartSource, PartState, Plan, Step

__all__ = [
    "ArpaEntry",
    "ArpaFormat",
    "RESEARCH_SCAN_FILE",
    "FLANGE_TOLERANCE_M",
    "parse_arpa",
    "loads_arpa",
    "read_research_scan",
    "fit_transform",
    "research_cell_transform",
    "arpa_to_plan",
    "plan_to_arpa",
    "label_kind",
]

ArpaFormat = Literal["parts_list", "inventory"]

RESEARCH_SCAN_FILE = "arpa_ws_hyundai_ioniq_parts_list.json"
"""The research cell's scan of the Ioniq 5 top cover, shipped in `rapid/plan/data/`."""

FLANGE_TOLERANCE_M = 0.015
"""A detection within this height of the median height lies on the cover's flange [m]."""

_KEY = re.compile(r"^(?P<label>[A-Za-z][A-Za-z0-9 ]*?)_(?P<index>\d{1,9})$")

_NOTE_KEY = re.compile(r"arpa key '([^']+)'")

_LABEL_KINDS: dict[str, PartKind] = {
    "nut": PartKind.NUT,
    "screw": PartKind.SCREW,
    "interior screw": PartKind.SCREW,
    "large screw": PartKind.SCREW,
    "bolt": PartKind.BOLT,
    "busbar": PartKind.BUSBAR,
    "orange cover": PartKind.COVER,
    "cover": PartKind.COVER,
    "cable": PartKind.CABLE,
    "wire harness": PartKind.WIRE_HARNESS,
    "module": PartKind.MODULE,
}


def label_kind(label: str) -> PartKind:
    """The part kind of an open-vocabulary label (`other` when not a known one)."""
    return _LABEL_KINDS.get(label.strip().lower(), PartKind.OTHER)


@dataclass(frozen=True)
class ArpaEntry:
    """One entry of a research-system file: `key` as written, its label text and position [m]."""

    key: str
    label: str  # lower case, e.g. "screw hole"
    index: int
    p: tuple[float, float, float]
    is_removed: bool | None = None  # None in a parts list


def _number(v: Any, path: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlanError(f"expected a number, got {type(v).__name__} {v!r}"[:200], path=path)
    x = float(v)
    if not math.isfinite(x) or abs(x) > 1e3:
        raise PlanError(f"position must be finite and within 1000 m, got {v!r}", path=path)
    return x


def _position(v: Any, path: str) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise PlanError(f"expected [x, y, z] in metres, got {json.dumps(v)[:80]}", path=path)
    return (_number(v[0], f"{path}[0]"), _number(v[1], f"{path}[1]"), _number(v[2], f"{path}[2]"))


def parse_arpa(data: Any) -> tuple[ArpaFormat, list[ArpaEntry]]:
    """Validate a decoded research-system document; the format is recognised from its values.

    Raises `PlanError` naming the key at fault (`Nut_3.location[2]`).
    """
    if not isinstance(data, dict) or not data:
        raise PlanError('expected a non-empty JSON object {"Label_n": ...}', path="<root>")
    fmt: ArpaFormat | None = None
    entries: list[ArpaEntry] = []
    for key, value in data.items():
        m = _KEY.match(key) if isinstance(key, str) else None
        if m is None:
            raise PlanError(
                f"key {key!r} is not '<Label>_<n>' (e.g. 'Nut_0', 'Screw Hole_4')", path=repr(key)
            )
        this: ArpaFormat = "inventory" if isinstance(value, dict) else "parts_list"
        if fmt is None:
            fmt = this
        elif this != fmt:
            raise PlanError(
                f"mixes formats: earlier entries are a {fmt.replace('_', ' ')}, this one is not",
                path=key,
            )
        if this == "parts_list":
            p, removed = _position(value, key), None
        else:
            extra = set(value) - {"location", "is_removed"}
            if extra:
                raise PlanError(
                    f"unknown field(s) {sorted(extra)}", path=f"{key}.{sorted(extra)[0]}"
                )
            if "location" not in value:
                raise PlanError("missing field 'location'", path=f"{key}.location")
            p = _position(value["location"], f"{key}.location")
            removed = value.get("is_removed", False)
            if not isinstance(removed, bool):
                raise PlanError(
                    f"expected true or false, got {removed!r}", path=f"{key}.is_removed"
                )
        label = m.group("label").strip().lower()
        entries.append(ArpaEntry(key, label, int(m.group("index")), p, removed))
    assert fmt is not None
    return fmt, entries


def loads_arpa(text: str | bytes, source: str = "") -> tuple[ArpaFormat, list[ArpaEntry]]:
    """Parse research-system JSON text (duplicate keys are refused, not silently merged)."""

    def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                raise PlanError(f"{source + ': ' if source else ''}duplicate key {k!r}", path=k)
            out[k] = v
        return out

    try:
        data = json.loads(text, object_pairs_hook=_pairs, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise PlanError(
            f"{source + ': ' if source else ''}not valid JSON at line {exc.lineno} column "
            f"{exc.colno}: {exc.msg}",
            path="<root>",
        ) from None
    except (ValueError, RecursionError) as exc:
        if isinstance(exc, PlanError):
            raise
        raise PlanError(f"not valid JSON: {exc}", path="<root>") from None
    return parse_arpa(data)


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


@lru_cache(maxsize=1)
def read_research_scan() -> tuple[ArpaEntry, ...]:
    """The research cell's scan of the Ioniq 5 top cover (100 detections, `arpa` frame)."""
    text = resources.files("rapid.plan").joinpath("data", RESEARCH_SCAN_FILE).read_text("utf-8")
    return tuple(loads_arpa(text, RESEARCH_SCAN_FILE)[1])


def fit_transform(points_arpa: np.ndarray, pack_height_m: float) -> np.ndarray:
    """Fit `T_battery_arpa` to a scan of a pack's top cover.

    1. flange height z_f: the median height of the detections; detections within
       `FLANGE_TOLERANCE_M` of it lie on the flange (the others have depth errors).
    2. yaw: the principal axis of the flange detections in the horizontal plane, refined by a
       common-slope line fit through the two long rows of fasteners (|minor coordinate| > 35 % of
       the width), so the dense nut clusters at the ends do not bias it.
    3. centre: the centre of the flange detections' bounding box in the aligned axes.
    The result maps the centre to (0, 0, pack_height_m), the long axis to +x, z up (no tilt).

    Args:
        points_arpa: (N, 3) positions [m], z up.
        pack_height_m: height of the cover flange above the pack's footprint [m].
    """
    P = np.asarray(points_arpa, dtype=float).reshape(-1, 3)
    if len(P) < 6 or not np.all(np.isfinite(P)):
        raise PlanError("need at least 6 finite points to fit the pack's frame", path="<root>")
    z_f = float(np.median(P[:, 2]))
    xy = P[np.abs(P[:, 2] - z_f) <= FLANGE_TOLERANCE_M, :2]
    if len(xy) < 6:
        raise PlanError("fewer than 6 detections lie on a common flange height", path="<root>")
    mean = xy.mean(axis=0)
    axis = np.linalg.svd(xy - mean)[2][0]
    if axis[0] < 0:
        axis = -axis
    minor = np.array([-axis[1], axis[0]])
    u, v = (xy - mean) @ axis, (xy - mean) @ minor
    width = v.max() - v.min()
    yaw = math.atan2(axis[1], axis[0])
    rows = [v > 0.35 * width, v < -0.35 * width]
    if all(r.sum() >= 2 for r in rows):
        du = np.concatenate([u[r] - u[r].mean() for r in rows])
        dv = np.concatenate([v[r] - v[r].mean() for r in rows])
        if du @ du > 0:
            yaw += math.atan((du @ dv) / (du @ du))
    c, s = math.cos(yaw), math.sin(yaw)
    R_battery_arpa = np.array([[c, s], [-s, c]])
    aligned = xy @ R_battery_arpa.T
    centre = R_battery_arpa.T @ ((aligned.min(axis=0) + aligned.max(axis=0)) / 2)
    T = np.eye(4)
    T[:2, :2] = R_battery_arpa
    T[:2, 3] = -R_battery_arpa @ centre
    T[2, 3] = pack_height_m - z_f
    return T


def research_cell_transform(pack_height_m: float | None = None) -> np.ndarray:
    """`T_battery_arpa` of the research cell's scan (default pack height: the default CellSpec)."""
    if pack_height_m is None:
        from rapid.cell.spec import CellSpec

        pack_height_m = CellSpec.default().battery.size_m[2]
    return _research_transform(float(pack_height_m)).copy()


@lru_cache(maxsize=8)
def _research_transform(pack_height_m: float) -> np.ndarray:
    return fit_transform(np.array([e.p for e in read_research_scan()]), pack_height_m)


def _apply(T: np.ndarray, p: tuple[float, float, float]) -> tuple[float, float, float]:
    q = T[:3, :3] @ np.asarray(p, dtype=float) + T[:3, 3]
    return (float(q[0]), float(q[1]), float(q[2]))


def arpa_to_plan(
    entries: list[ArpaEntry],
    T_battery_arpa: np.ndarray,
    plan_id: str = "arpa-import",
    name: str = "imported from the research system",
    source: str = "",
) -> Plan:
    """One step holding one part per entry (no deduplication: the file is taken as it is).

    Part ids are the keys; labels the keys' label text; poses `T_battery_arpa @ p` with the
    identity orientation (z up); source `vision`; state from `is_removed` (inventory format).
    """
    parts = [
        Part(
            id=e.key.replace(" ", "_"),
            label=e.label,
            kind=label_kind(e.label),
            pose=Pose.from_xyz(*_apply(T_battery_arpa, e.p)),
            state=PartState.REMOVED if e.is_removed else PartState.PENDING,
            is_removed=bool(e.is_removed),
            source=PartSource.VISION,
            notes=f"arpa key {e.key!r}",
        )
        for e in entries
    ]
    step = Step(
        id="s01",
        name="imported parts",
        description=f"parts imported from {source or 'a research-system file'}",
        parts=parts,
    )
    return Plan(id=plan_id, name=name, steps=[step], description=f"imported from {source}".strip())


def _arpa_key(part: Part, used: set[str], counters: dict[str, int]) -> str:
    m = _NOTE_KEY.search(part.notes)  # an imported part remembers its original key
    if m and _KEY.match(m.group(1)) and m.group(1) not in used:
        return m.group(1)
    if _KEY.match(part.id) and part.id not in used:
        return part.id
    label = " ".join(w.capitalize() for w in part.label.split()) or "Part"
    label = re.sub(r"[^A-Za-z0-9 ]", "", label) or "Part"
    if not label[0].isalpha():
        label = "Part " + label
    while True:
        n = counters.get(label, 0)
        counters[label] = n + 1
        key = f"{label}_{n}"
        if key not in used:
            return key


def plan_to_arpa(
    plan: Plan,
    T_battery_arpa: np.ndarray,
    fmt: ArpaFormat = "inventory",
    step_ids: list[str] | None = None,
) -> tuple[dict[str, Any], list[str]]:
    """The plan's registered parts in a research-system format, positions in the `arpa` frame.

    Returns (document, ids of the parts left out because they have no pose yet). Keys: the
    original key of an imported part, else the part id when it has the `Label_n` form, else
    `<Label>_<n>` numbered per label.
    """
    T_arpa_battery = invert(np.asarray(T_battery_arpa, dtype=float))
    wanted = set(step_ids) if step_ids else None
    if wanted:
        unknown = wanted - {s.id for s in plan.steps}
        if unknown:
            raise PlanError(f"unknown step(s) {sorted(unknown)}", path="steps")
    out: dict[str, Any] = {}
    skipped: list[str] = []
    used: set[str] = set()
    counters: dict[str, int] = {}
    for step, part in plan.iter_parts():
        if wanted is not None and step.id not in wanted:
            continue
        if part.pose is None:
            skipped.append(part.id)
            continue
        key = _arpa_key(part, used, counters)
        used.add(key)
        p = list(_apply(T_arpa_battery, tuple(part.pose.position.array())))
        out[key] = p if fmt == "parts_list" else {"location": p, "is_removed": part.is_removed}
    return out, skipped
