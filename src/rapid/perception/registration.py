"""Registration: match the object memory to the plan's nominal parts and estimate the pack's offset.

1. Coarse offset: every same-label (detection - nominal) difference votes; the translation with the
   most votes within `vote_radius_m` wins (robust to missed and false parts, no initial guess).
2. Refinement: per label, a Hungarian assignment (scipy `linear_sum_assignment`) on the distance
   between detections and offset nominal parts, gated at `max_match_m`; then a rigid fit (rotation
   about z plus a 3D translation, weighted least squares) on the matched pairs; repeated until the
   matches stop changing.
3. Result: matched pairs (part id, memory object id, residual), missed parts, unmatched detections
   (false positives), and `T_world_offset` (the pack's displacement, applied to the nominal poses:
   `T_world_part_actual ~= T_world_offset @ T_world_part_nominal`).

All positions in `world` [m].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from rapid.errors import ValidationError
from rapid.perception.labels import normalise_label

__all__ = [
    "NominalPart",
    "Observed",
    "Match",
    "RegistrationResult",
    "register",
    "fit_rigid_z",
    "update_plan",
]


@dataclass(frozen=True)
class NominalPart:
    """A plan part as the registration sees it: id, text label, nominal position in `world` [m]."""

    id: str
    label: str
    p_world: np.ndarray


@dataclass(frozen=True)
class Observed:
    """A fused detection: memory object id, label, centroid in `world` [m], probability."""

    id: int
    label: str
    p_world: np.ndarray
    probability: float = 1.0


@dataclass(frozen=True)
class Match:
    part_id: str
    object_id: int
    label: str
    distance_m: float
    p_world: np.ndarray
    probability: float


@dataclass
class RegistrationResult:
    """Matches, misses, false positives and the pack offset `T_world_offset` (4x4)."""

    matches: list[Match]
    missed: list[str]
    false_positives: list[int]
    T_world_offset: np.ndarray
    iterations: int
    residual_median_m: float = float("nan")
    per_label: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def offset_m(self) -> np.ndarray:
        return self.T_world_offset[:3, 3].copy()

    @property
    def yaw_rad(self) -> float:
        R = self.T_world_offset
        return float(np.arctan2(R[1, 0], R[0, 0]))


def fit_rigid_z(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """4x4 T (rotation about z, 3D translation) minimising sum w |T src - dst|^2 (weighted Kabsch)."""
    src = np.asarray(src, float).reshape(-1, 3)
    dst = np.asarray(dst, float).reshape(-1, 3)
    w = np.ones(len(src)) if w is None else np.asarray(w, float)
    W = w.sum()
    cs = (w[:, None] * src).sum(0) / W
    cd = (w[:, None] * dst).sum(0) / W
    T = np.eye(4)
    if len(src) >= 2:
        a = src[:, :2] - cs[:2]
        b = dst[:, :2] - cd[:2]
        s = float((w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])).sum())
        c = float((w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])).sum())
        th = np.arctan2(s, c) if (abs(s) + abs(c)) > 0 else 0.0
        R = np.array(
            [[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]]
        )
    else:
        R = np.eye(3)
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    return T


def _vote_offset(
    nominal: Sequence[NominalPart], observed: Sequence[Observed], radius: float, max_offset: float
) -> np.ndarray:
    diffs = []
    for lab in {n.label for n in nominal}:
        P = np.array([n.p_world for n in nominal if n.label == lab])
        Q = np.array([o.p_world for o in observed if o.label == lab])
        if len(P) == 0 or len(Q) == 0:
            continue
        d = (Q[:, None, :] - P[None, :, :]).reshape(-1, 3)
        diffs.append(d[np.linalg.norm(d, axis=1) <= max_offset])
    if not diffs:
        return np.zeros(3)
    D = np.concatenate(diffs)
    if len(D) == 0:
        return np.zeros(3)
    tree = cKDTree(D)
    counts = np.array([len(x) for x in tree.query_ball_point(D, r=radius)])
    best = int(np.argmax(counts))
    near = tree.query_ball_point(D[best], r=radius)
    return np.median(D[near], axis=0)


def register(
    nominal: Sequence[NominalPart],
    observed: Sequence[Observed],
    *,
    max_match_m: float = 0.02,
    max_offset_m: float = 0.15,
    vote_radius_m: float = 0.006,
    estimate_rotation: bool = True,
    max_iterations: int = 10,
) -> RegistrationResult:
    """Match observed objects to nominal parts per label and estimate the pack offset."""
    if max_match_m <= 0:
        raise ValidationError(f"must be > 0, got {max_match_m}", path="max_match_m")
    nominal = [
        NominalPart(n.id, normalise_label(n.label), np.asarray(n.p_world, float)) for n in nominal
    ]
    observed = [
        Observed(o.id, normalise_label(o.label), np.asarray(o.p_world, float), o.probability)
        for o in observed
    ]
    ids = [n.id for n in nominal]
    if len(set(ids)) != len(ids):
        raise ValidationError("nominal part ids must be unique", path="nominal")
    T = np.eye(4)
    T[:3, 3] = _vote_offset(nominal, observed, vote_radius_m, max_offset_m)
    prev: set[tuple[str, int]] | None = None
    matches: list[Match] = []
    iterations = 0
    for _ in range(max_iterations):
        iterations += 1
        matches = []
        for lab in sorted({n.label for n in nominal}):
            ns = [n for n in nominal if n.label == lab]
            os_ = [o for o in observed if o.label == lab]
            if not ns or not os_:
                continue
            P = np.array([n.p_world for n in ns])
            P = P @ T[:3, :3].T + T[:3, 3]
            Q = np.array([o.p_world for o in os_])
            C = np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2)
            big = 1e6
            Cg = np.where(max_match_m >= C, C, big)
            r, c = linear_sum_assignment(Cg)
            for i, j in zip(r, c, strict=True):
                if Cg[i, j] < big:
                    matches.append(
                        Match(
                            ns[i].id,
                            os_[j].id,
                            lab,
                            float(C[i, j]),
                            os_[j].p_world,
                            os_[j].probability,
                        )
                    )
        key = {(m.part_id, m.object_id) for m in matches}
        if len(matches) >= 1:
            nom = {n.id: n.p_world for n in nominal}
            src = np.array([nom[m.part_id] for m in matches])
            dst = np.array([m.p_world for m in matches])
            w = np.array([m.probability for m in matches]) + 1e-6
            if estimate_rotation and len(matches) >= 3:
                T = fit_rigid_z(src, dst, w)
            else:
                T = np.eye(4)
                T[:3, 3] = np.average(dst - src, axis=0, weights=w)
        if key == prev:
            break
        prev = key
    # Final residuals under the final transform.
    nom = {n.id: n.p_world for n in nominal}
    final = []
    for m in matches:
        p = T[:3, :3] @ nom[m.part_id] + T[:3, 3]
        final.append(
            Match(
                m.part_id,
                m.object_id,
                m.label,
                float(np.linalg.norm(p - m.p_world)),
                m.p_world,
                m.probability,
            )
        )
    matched_parts = {m.part_id for m in final}
    matched_objs = {m.object_id for m in final}
    missed = [n.id for n in nominal if n.id not in matched_parts]
    fps = [o.id for o in observed if o.id not in matched_objs]
    per_label: dict[str, dict[str, int]] = {}
    for lab in sorted({n.label for n in nominal} | {o.label for o in observed}):
        per_label[lab] = {
            "nominal": sum(n.label == lab for n in nominal),
            "found": sum(m.label == lab for m in final),
            "missed": sum(1 for n in nominal if n.label == lab and n.id not in matched_parts),
            "false_positives": sum(
                1 for o in observed if o.label == lab and o.id not in matched_objs
            ),
        }
    res_med = float(np.median([m.distance_m for m in final])) if final else float("nan")
    return RegistrationResult(final, missed, fps, T, iterations, res_med, per_label)


def update_plan(
    plan, result: RegistrationResult, T_world_battery: np.ndarray, *, move_missed: bool = True
):
    """A copy of `plan` with matched parts at their detected positions (source = vision,
    confidence = probability) and, with `move_missed`, unmatched registered parts moved by the pack
    offset (source unchanged). Orientations are rotated by the offset's yaw. Battery frame out."""
    from rapid.geometry import Pose
    from rapid.plan.models import PartSource

    T_bw = np.linalg.inv(np.asarray(T_world_battery, float))
    by_part = {m.part_id: m for m in result.matches}
    T_off = result.T_world_offset
    steps = []
    for step in plan.steps:
        parts = []
        for part in step.parts:
            if part.pose is None:
                parts.append(part)
                continue
            T_wp = np.asarray(T_world_battery, float) @ part.pose.matrix()
            T_new = T_off @ T_wp
            m = by_part.get(part.id)
            if m is not None:
                T_new[:3, 3] = m.p_world
                parts.append(
                    part.model_copy(
                        update={
                            "pose": Pose.from_matrix(T_bw @ T_new),
                            "source": PartSource.VISION,
                            "confidence": float(np.clip(m.probability, 0.0, 1.0)),
                        }
                    )
                )
            elif move_missed:
                parts.append(part.model_copy(update={"pose": Pose.from_matrix(T_bw @ T_new)}))
            else:
                parts.append(part)
        steps.append(step.model_copy(update={"parts": parts}))
    return plan.model_copy(update={"steps": steps})
