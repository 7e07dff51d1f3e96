"""Merging duplicate detections of one scan of a cover (used to build the Ioniq 5 template).

The research cell's scan holds two kinds of duplicate (paper, Discussion): the same fastener seen
twice a few millimetres apart, and "ghosts" from the active infrared on the black sheet metal: a
detection whose depth is several centimetres too deep, which also pushes it outward along the
camera ray. The rule, per label:

1. detections within `flange_tol_m` of the median height are on the flange; the rest are ghosts;
2. flange detections merge by complete linkage in the horizontal plane at `merge_radius_m` (no two
   members of a merged part farther apart than that; the fastener pitch on the cover is >= 41 mm);
3. a ghost joins the nearest merged part of its label within `ghost_radius_m`; ghosts with none
   merge among themselves (rule 2) and stay parts of their own, at the flange height and the
   horizontal position of their highest member (the smallest depth error), flagged `ghost_only`.

Positions are in whatever frame the input is (z up); metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Detection", "MergedPart", "deduplicate"]


@dataclass(frozen=True)
class Detection:
    key: str
    label: str
    p: tuple[float, float, float]


@dataclass(frozen=True)
class MergedPart:
    """A physical part: its position [m] and the detections merged into it."""

    label: str
    p: tuple[float, float, float]
    members: tuple[str, ...]
    ghost_only: bool  # every member had a depth error; z is the flange height


def _complete_linkage(xy: np.ndarray, radius: float) -> list[list[int]]:
    if len(xy) == 0:
        return []
    if len(xy) == 1:
        return [[0]]
    from scipy.cluster.hierarchy import fcluster, linkage

    ids = fcluster(linkage(xy, method="complete"), t=radius, criterion="distance")
    groups: dict[int, list[int]] = {}
    for i, c in enumerate(ids):
        groups.setdefault(int(c), []).append(i)
    return list(groups.values())


def deduplicate(
    detections: Sequence[Detection],
    *,
    flange_tol_m: float = 0.015,
    merge_radius_m: float = 0.035,
    ghost_radius_m: float = 0.060,
) -> list[MergedPart]:
    """Merge duplicates (see the module docstring); sorted by label, then angle about the centre."""
    if not detections:
        return []
    P = np.array([d.p for d in detections], dtype=float)
    z_f = float(np.median(P[:, 2]))
    centre = (P[:, :2].min(axis=0) + P[:, :2].max(axis=0)) / 2
    out: list[MergedPart] = []
    for label in sorted({d.label for d in detections}):
        idx = [i for i, d in enumerate(detections) if d.label == label]
        on = [i for i in idx if abs(P[i, 2] - z_f) <= flange_tol_m]
        off = [i for i in idx if abs(P[i, 2] - z_f) > flange_tol_m]
        groups = [[on[k] for k in g] for g in _complete_linkage(P[on, :2], merge_radius_m)]
        centroids = [P[g, :2].mean(axis=0) for g in groups]
        joined: list[list[int]] = [[] for _ in groups]
        orphans: list[int] = []
        for i in off:
            if groups:
                dist = [float(np.linalg.norm(P[i, :2] - c)) for c in centroids]
                k = int(np.argmin(dist))
                if dist[k] < ghost_radius_m:
                    joined[k].append(i)
                    continue
            orphans.append(i)
        for g, extra in zip(groups, joined, strict=True):
            p = P[g].mean(axis=0)
            members = tuple(detections[i].key for i in sorted(g + extra))
            out.append(MergedPart(label, (float(p[0]), float(p[1]), float(p[2])), members, False))
        for g in _complete_linkage(P[orphans, :2], merge_radius_m):
            members_i = [orphans[k] for k in g]
            top = max(members_i, key=lambda i: P[i, 2])
            members = tuple(detections[i].key for i in sorted(members_i))
            out.append(MergedPart(label, (float(P[top, 0]), float(P[top, 1]), z_f), members, True))

    def order(m: MergedPart) -> tuple[str, float]:
        return m.label, math.atan2(m.p[1] - centre[1], m.p[0] - centre[0])

    return sorted(out, key=order)
