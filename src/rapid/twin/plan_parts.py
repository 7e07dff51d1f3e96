"""From a `rapid.plan.Plan` to the world's nominal parts: looks, and poses for unregistered parts.

A plan's parts map onto the twin's looks (`rapid.twin.appearance`) by label, then by kind
(`"large screw"` -> a hex flange bolt, `"module screw"` -> an interior screw, any `busbar` -> a
copper bar, `kind=cover` -> the top cover itself). Parts with a pose keep it (`battery` frame).

Parts without a pose on the cover take a mirrored sibling's place (see `nominal_parts`); parts
without a pose inside the pack ("to be registered by a scan") still need a true place in the twin: `interior_layout` puts them on a deterministic layout inside the pack, under the
cover — modules in a grid, module screws on the module joints, interconnects across them, the
large busbars and cables along the middle, harnesses beside them. The layout is nominal; the world
adds its placement error on top as for every other part. Frames: `battery`; units: m.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.geometry import rot_z, translation
from rapid.twin.appearance import (
    APPEARANCE_LABELS,
    METRIC_COARSE_PITCH_M,
    ThreadSpec,
    nominal_height_m,
    thread_for,
    thread_scale,
)
from rapid.twin.cover import FLANGE_WIDTH_M
from rapid.twin.world import NominalPart

__all__ = ["look_of", "nominal_parts", "interior_layout", "INTERIOR_DEPTH_M", "MODULE_GRID"]

INTERIOR_DEPTH_M = 0.06
"""The module tops lie this far below the cover's panel [m]."""
MODULE_GRID = (16, 2)
"""Modules along the pack's length and across it."""

_KIND_LOOKS = {
    "screw": "screw",
    "nut": "nut",
    "bolt": "bolt",
    "busbar": "busbar",
    "cable": "cable",
    "wire_harness": "wire harness",
    "module": "battery module",
    "connector": "orange cover",
}


def _norm(text: str) -> str:
    return " ".join(str(text).replace("_", " ").lower().split())


def look_of(label: str, kind: str | None = None) -> str:
    """The look (`APPEARANCE_LABELS`) of a plan label and kind (`PartKind` value)."""
    lab = _norm(label)
    if lab in APPEARANCE_LABELS:
        return lab
    kind = (kind or "").lower()
    if kind == "cover":
        return "orange cover" if "orange" in lab else "top cover"
    if "busbar" in lab or "bus bar" in lab:
        return "busbar"
    return _KIND_LOOKS.get(kind, "other")


def nominal_parts(spec: CellSpec, plan, *, seed: int = 0) -> list[NominalPart]:
    """The plan's parts as `NominalPart`s (see the module docstring).

    Parts of the steps before the one that removes the top cover are on the cover; the later
    steps' parts are inside the pack. An on-cover part without a pose takes the mirror image
    (across the pack's long axis) of a posed part of its step that has no partner there — the
    cover's fastener patterns are symmetric; inside parts go on `interior_layout`. `seed` is
    unused (the layout is deterministic) and kept for symmetry with the world."""
    del seed
    steps = [step.id for step in plan.steps]
    cover_step = next(
        (
            step.id
            for step, part in plan.iter_parts()
            if look_of(part.label, getattr(part.kind, "value", part.kind)) == "top cover"
        ),
        None,
    )
    cover_at = steps.index(cover_step) if cover_step is not None else None
    out: list[NominalPart] = []
    unposed: list[tuple[str, str, str, str | None]] = []  # id, label, look, step
    on_cover_unposed: list[tuple] = []
    for step, part in plan.iter_parts():
        kind = getattr(part.kind, "value", part.kind)
        look = look_of(part.label, kind)
        under = None if cover_at is None else steps.index(step.id) > cover_at
        if look == "top cover":
            T = part.pose.matrix() if part.pose is not None else np.eye(4)
            out.append(NominalPart(part.id, part.label, T, step.id, under_cover=False, look=look))
        elif part.pose is not None:
            out.append(
                NominalPart(
                    part.id,
                    part.label,
                    part.pose.matrix(),
                    step.id,
                    under_cover=under,
                    look=look,
                    thread=_thread(part, look),
                    scale=_scale(part, look),
                )
            )
        elif under is False:
            on_cover_unposed.append((step, part, look))
        else:
            unposed.append((part.id, part.label, look, step.id))
    for step, part, look in on_cover_unposed:
        T = _mirror_slot(spec, [p for p in out if p.step_id == step.id])
        if T is None:
            unposed.append((part.id, part.label, look, step.id))
            continue
        out.append(
            NominalPart(
                part.id, part.label, T, step.id, under_cover=False, look=look,
                thread=_thread(part, look), scale=_scale(part, look),
            )
        )  # fmt: skip
    return out + interior_layout(spec, unposed, getattr(plan, "pack", None))


def _mirror_slot(spec: CellSpec, siblings: list[NominalPart]) -> np.ndarray | None:
    """The mirror (y -> -y) of the sibling whose mirror image is farthest from every sibling."""
    if not siblings:
        return None
    pts = np.array([p.T_battery_part[:3, 3] for p in siblings])
    best, best_d = None, 0.03  # a mirror within 3 cm of a sibling is taken already
    for p in siblings:
        m = p.T_battery_part.copy()
        m[1, 3] = -m[1, 3]
        d = float(np.min(np.linalg.norm(pts[:, :2] - m[:2, 3], axis=1)))
        if d > best_d:
            best, best_d = m, d
    del spec
    return best


def _scale(part, look: str) -> float:
    """The look's size for the plan's thread size (1: no thread given, or the look's own)."""
    fastener = getattr(part, "fastener", None)
    thread = getattr(getattr(fastener, "thread", None), "value", None)
    return thread_scale(look, thread)


def _thread(part, look: str) -> ThreadSpec | None:
    """The look's thread, with the plan's thread size (pitch) and torque where it gives them."""
    base = thread_for(look)
    fastener = getattr(part, "fastener", None)
    if base is None or fastener is None:
        return base
    size = getattr(fastener.thread, "value", fastener.thread)
    pitch = METRIC_COARSE_PITCH_M.get(size, base.pitch_m) if size else base.pitch_m
    torque = fastener.nominal_torque_nm() or base.tightening_torque_nm
    engaged = fastener.thread_length_m or base.engaged_m
    return ThreadSpec(pitch_m=pitch, engaged_m=engaged, tightening_torque_nm=torque)


def _T(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return translation(x, y, z) @ rot_z(yaw)


def interior_layout(
    spec: CellSpec, parts: Sequence[tuple[str, str, str, str | None]], pack=None
) -> list[NominalPart]:
    """Nominal poses inside the pack for (id, label, look, step) tuples (see the module doc):
    the pack description's outline, module grid and depth (`pack`; None: the cell's outline,
    `MODULE_GRID`, `INTERIOR_DEPTH_M`)."""
    if pack is None:
        L, W, H = spec.battery.size_m
        z0 = H - INTERIOR_DEPTH_M
        rim = FLANGE_WIDTH_M
        nx, ny = MODULE_GRID
    else:
        L, W, _ = pack.outline.size_m
        z0 = pack.top_z_m - pack.interior.depth_m
        rim = pack.cover.flange_width_m or FLANGE_WIDTH_M
        nx, ny = pack.interior.module_grid
    hx, hy = 0.5 * L - rim, 0.5 * W - rim
    mx, my = 2 * hx / nx, 2 * hy / ny  # module pitch
    by_look: dict[str, list[tuple[str, str, str | None]]] = defaultdict(list)
    for pid, label, look, step in parts:
        by_look[look].append((pid, label, step))
    out: list[NominalPart] = []

    def place(looks: tuple[str, ...], slots: list[np.ndarray]) -> None:
        items = [(look, *item) for look in looks for item in by_look.pop(look, [])]
        for k, (look, pid, label, step) in enumerate(items):
            h = nominal_height_m(look)
            T = slots[k % len(slots)].copy() if slots else _T(0, 0, z0)
            if slots and k >= len(slots):  # more parts than slots: stack them along y
                T = translation(0, 0.02 * (k // len(slots)), 0) @ T
            T[2, 3] += h
            size = (mx, my) if look == "battery module" else None
            out.append(NominalPart(pid, label, T, step, under_cover=True, look=look, size_m=size))

    # modules: a grid of tops at z0 (the part frame at the centre of the top)
    place(
        ("battery module",),
        [_T(-hx + (i + 0.5) * mx, -hy + (j + 0.5) * my, z0) for i in range(nx) for j in range(ny)],
    )
    # module screws: on the joints between modules, four rows across
    rows = [-hy + f * 2 * hy for f in (0.12, 0.38, 0.62, 0.88)]
    joints = [-hx + i * mx for i in range(1, nx)]
    place(
        ("module screw", "interior screw"),
        [_T(x, y, z0) for x in joints for y in rows]
        + [_T(x, y, z0) for x in (-hx + 0.02, hx - 0.02) for y in rows],
    )
    # interconnects (small busbars): across every other joint, in the middle of each module row
    small = [_T(x, y, z0, 0.0) for x in joints for y in (-0.5 * hy, 0.5 * hy)]
    place(("small busbar",), small[::2] + small[1::2])
    # long busbars and cables along the middle channel, harnesses beside them
    mid = [_T(-hx + (i + 0.5) * 2 * hx / 8, 0.0, z0) for i in range(8)]
    place(("cable",), [_T(-0.35, 0.03, z0), _T(0.35, -0.03, z0)])
    place(("wire harness",), [_T(-hx + (i + 0.5) * 2 * hx / 8, 0.09, z0) for i in range(8)])
    bars = [
        translation(0, -0.07 * (k % 2 + 1), 0) @ m @ rot_z(math.pi / 2) for k, m in enumerate(mid)
    ]
    place(
        ("busbar", "large busbar", "controller busbar"),
        bars + [translation(0.06, 0, 0) @ b for b in bars],
    )
    place(tuple(by_look), [_T(-hx + (i + 0.5) * 2 * hx / 16, -0.2, z0) for i in range(16)])
    return out
