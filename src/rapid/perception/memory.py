"""The object memory: 3D detections fused across views in a kD-tree (scipy's cKDTree).

Each new `Detection3D` either merges into an earlier object of the same label or starts a new one.
Two association rules are implemented:

- `"iou"` — the paper's rule: merge when the axis-aligned 3D IoU with an earlier object of the
  same label exceeds `iou_threshold` (tau). Fasteners are ~1 cm across, where a few millimetres of
  depth noise already halve the IoU, so this rule splits one fastener into several objects.
- `"distance"` (the default; see docs/vision.md for the measured comparison) — merge with the
  nearest same-label object when the centroids are closer than `merge_distance_m`, or when at least
  `overlap_fraction` of the new detection's points lie within `overlap_radius_m` of the object's
  points (point overlap, for large parts whose centroid moves with the view).

Merged objects keep a score-weighted running mean of centroid and box, the number of observations,
and a label vote; `query()` returns (label, centroid, box, probability). Operator edits: `reject()`
(a false positive: the object stays, flagged, so later detections at that place stay rejected
instead of resurrecting it) and `add_part()` (a false negative, at a pose, probability 1).
Frames: everything in `world` [m].
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from rapid.errors import ValidationError
from rapid.perception.labels import normalise_label
from rapid.perception.lifting import Detection3D

__all__ = ["MemoryObject", "ObjectMemory", "aabb_iou", "AssociationRule"]

AssociationRule = Literal["distance", "iou"]


def aabb_iou(a_min: np.ndarray, a_max: np.ndarray, b_min: np.ndarray, b_max: np.ndarray) -> float:
    """Intersection over union of two axis-aligned 3D boxes (volumes; degenerate boxes give 0)."""
    lo = np.maximum(a_min, b_min)
    hi = np.minimum(a_max, b_max)
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    va = float(np.prod(np.clip(a_max - a_min, 0.0, None)))
    vb = float(np.prod(np.clip(b_max - b_min, 0.0, None)))
    union = va + vb - inter
    return inter / union if union > 0 else 0.0


@dataclass
class MemoryObject:
    """One fused object in `world`.

    id: stable integer id; label: text; p_world: (3,) centroid [m]; aabb_min / aabb_max: (3,) box
    [m]; probability: mean detector confidence over its observations (1.0 for an operator's part);
    n_obs: observations merged; status: "active" | "rejected"; source: "vision" | "operator".
    """

    id: int
    label: str
    p_world: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    probability: float
    n_obs: int = 1
    status: str = "active"
    source: str = "vision"
    weight: float = 0.0
    points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    note: str = ""

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.aabb_min, self.aabb_max

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "label": self.label,
            "p_world": [float(v) for v in self.p_world],
            "aabb_min": [float(v) for v in self.aabb_min],
            "aabb_max": [float(v) for v in self.aabb_max],
            "probability": float(self.probability),
            "n_obs": int(self.n_obs),
            "status": self.status,
            "source": self.source,
            "weight": float(self.weight),
            "note": self.note,
        }

    @classmethod
    def from_dict(cls, d: dict) -> MemoryObject:
        return cls(
            id=int(d["id"]),
            label=str(d["label"]),
            p_world=np.asarray(d["p_world"], float),
            aabb_min=np.asarray(d["aabb_min"], float),
            aabb_max=np.asarray(d["aabb_max"], float),
            probability=float(d["probability"]),
            n_obs=int(d.get("n_obs", 1)),
            status=str(d.get("status", "active")),
            source=str(d.get("source", "vision")),
            weight=float(d.get("weight", d["probability"])),
            note=str(d.get("note", "")),
        )


class ObjectMemory:
    """kD-tree memory of fused 3D detections.

    Args:
        rule: "distance" (default) or "iou" (the paper's rule).
        merge_distance_m: centroid gate of the distance rule, and the search radius of both rules.
        iou_threshold: tau of the IoU rule.
        overlap_radius_m / overlap_fraction: the point-overlap test of the distance rule.
        max_points: points kept per object for the overlap test.
    """

    def __init__(
        self,
        rule: AssociationRule = "distance",
        merge_distance_m: float = 0.012,
        iou_threshold: float = 0.25,
        overlap_radius_m: float = 0.003,
        overlap_fraction: float = 0.5,
        max_points: int = 256,
        search_radius_m: float = 0.06,
    ) -> None:
        if rule not in ("distance", "iou"):
            raise ValidationError(f"unknown rule {rule!r}; use 'distance' or 'iou'", path="rule")
        if merge_distance_m <= 0:
            raise ValidationError(f"must be > 0, got {merge_distance_m}", path="merge_distance_m")
        if not 0 <= iou_threshold < 1:
            raise ValidationError(f"must be in [0, 1), got {iou_threshold}", path="iou_threshold")
        self.rule: AssociationRule = rule
        self.merge_distance_m = float(merge_distance_m)
        self.iou_threshold = float(iou_threshold)
        self.overlap_radius_m = float(overlap_radius_m)
        self.overlap_fraction = float(overlap_fraction)
        self.max_points = int(max_points)
        self.search_radius_m = max(float(search_radius_m), self.merge_distance_m)
        self._objects: dict[int, MemoryObject] = {}
        self._next_id = 1
        self._tree: cKDTree | None = None
        self._tree_ids: list[int] = []
        self._rng = np.random.default_rng(0)
        self._views: list[tuple[np.ndarray, object]] = []  # (T_camera_world, intrinsics)

    # ------------------------------------------------------------------ internals
    def __len__(self) -> int:
        return len(self._objects)

    def _tree_dirty(self) -> None:
        self._tree = None

    def _ensure_tree(self) -> None:
        if self._tree is None and self._objects:
            self._tree_ids = list(self._objects)
            self._tree = cKDTree(np.array([self._objects[i].p_world for i in self._tree_ids]))

    def _candidates(self, p_world: np.ndarray, radius: float) -> list[MemoryObject]:
        self._ensure_tree()
        if self._tree is None:
            return []
        idx = self._tree.query_ball_point(p_world, r=radius)
        return [self._objects[self._tree_ids[i]] for i in idx]

    def _overlap(self, det: Detection3D, obj: MemoryObject) -> float:
        if len(det.points_world) == 0 or len(obj.points_world) == 0:
            return 0.0
        d, _ = cKDTree(obj.points_world).query(det.points_world, k=1)
        return float(np.mean(d <= self.overlap_radius_m))

    def _match(self, det: Detection3D) -> MemoryObject | None:
        cands = [
            o for o in self._candidates(det.p_world, self.search_radius_m) if o.label == det.label
        ]
        if not cands:
            return None
        if self.rule == "iou":
            best, best_iou = None, self.iou_threshold
            for o in cands:
                iou = aabb_iou(det.aabb_min, det.aabb_max, o.aabb_min, o.aabb_max)
                if iou > best_iou:
                    best, best_iou = o, iou
            return best
        dists = [float(np.linalg.norm(o.p_world - det.p_world)) for o in cands]
        k = int(np.argmin(dists))
        if dists[k] <= self.merge_distance_m:
            return cands[k]
        for o in sorted(cands, key=lambda o: np.linalg.norm(o.p_world - det.p_world)):
            if self._overlap(det, o) >= self.overlap_fraction:
                return o
        return None

    # ------------------------------------------------------------------ public API
    def add(self, det: Detection3D) -> MemoryObject:
        """Merge a detection into the memory; returns the object it merged into or created."""
        label = normalise_label(det.label)
        p = np.asarray(det.p_world, float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValidationError(f"needs a finite centroid, got {det.p_world}", path="p_world")
        if not 0.0 <= det.score <= 1.0:
            raise ValidationError(f"must be in [0, 1], got {det.score}", path="score")
        det = Detection3D(
            label, p, np.asarray(det.aabb_min, float), np.asarray(det.aabb_max, float), float(det.score),
            det.n_points, np.asarray(det.points_world, float).reshape(-1, 3), det.box_xyxy,
        )  # fmt: skip
        obj = self._match(det)
        w = max(det.score, 1e-3)
        if obj is None:
            obj = MemoryObject(
                id=self._next_id,
                label=label,
                p_world=p.copy(),
                aabb_min=det.aabb_min.copy(),
                aabb_max=det.aabb_max.copy(),
                probability=det.score,
                weight=w,
                points_world=det.points_world[: self.max_points].copy(),
            )
            self._objects[obj.id] = obj
            self._next_id += 1
            self._tree_dirty()
            return obj
        if obj.source == "operator":  # an operator's part is not moved by vision
            obj.n_obs += 1
            return obj
        W = obj.weight + w
        obj.p_world = (obj.p_world * obj.weight + p * w) / W
        obj.aabb_min = (obj.aabb_min * obj.weight + det.aabb_min * w) / W
        obj.aabb_max = (obj.aabb_max * obj.weight + det.aabb_max * w) / W
        obj.probability = (obj.probability * obj.n_obs + det.score) / (obj.n_obs + 1)
        obj.n_obs += 1
        obj.weight = W
        if len(det.points_world):
            pts = np.concatenate([obj.points_world, det.points_world])
            if len(pts) > self.max_points:
                pts = pts[self._rng.choice(len(pts), self.max_points, replace=False)]
            obj.points_world = pts
        self._tree_dirty()
        return obj

    def add_many(self, dets: Iterable[Detection3D]) -> list[MemoryObject]:
        return [self.add(d) for d in dets]

    def note_view(self, T_world_camera: np.ndarray, intrinsics) -> None:
        """Record that a frame was taken from `T_world_camera` (for `support`)."""
        self._views.append((np.linalg.inv(np.asarray(T_world_camera, float)), intrinsics))

    def copy_views_from(self, other: ObjectMemory) -> None:
        """Take over the views noted by another memory (to fuse the same scan another way)."""
        self._views.extend(other._views)

    @property
    def n_views(self) -> int:
        return len(self._views)

    def views_seeing(self, p_world: np.ndarray, margin_px: float = 12.0) -> int:
        """How many noted views had `p_world` inside the image (by `margin_px`) and depth range."""
        n = 0
        p = np.asarray(p_world, float)
        for T_cw, K in self._views:
            pc = T_cw[:3, :3] @ p + T_cw[:3, 3]
            if not K.depth_min_m <= pc[2] <= K.depth_max_m:
                continue
            u = K.fx * pc[0] / pc[2] + K.cx
            v = K.fy * pc[1] / pc[2] + K.cy
            if (
                margin_px <= u <= K.width - 1 - margin_px
                and margin_px <= v <= K.height - 1 - margin_px
            ):
                n += 1
        return n

    def support(self, obj: MemoryObject) -> float:
        """Observations / views that saw the object's place (1.0 when no views were noted).

        A real part is detected in most views that see it; a multipath ghost or a one-off false
        detection is not, so a low support marks it."""
        if not self._views or obj.source == "operator":
            return 1.0
        seen = self.views_seeing(obj.p_world)
        return 1.0 if seen == 0 else min(1.0, obj.n_obs / seen)

    def get(self, object_id: int) -> MemoryObject:
        try:
            return self._objects[int(object_id)]
        except KeyError:
            raise ValidationError(f"no object with id {object_id}", path="object_id") from None

    def objects(self, include_rejected: bool = False) -> list[MemoryObject]:
        return [o for o in self._objects.values() if include_rejected or o.status == "active"]

    def query(
        self,
        label: str | None = None,
        *,
        near_world: np.ndarray | None = None,
        radius_m: float | None = None,
        min_probability: float = 0.0,
        min_observations: int = 1,
        min_support: float = 0.0,
        resolve_conflicts: bool = True,
    ) -> list[tuple[str, np.ndarray, tuple[np.ndarray, np.ndarray], float]]:
        """Active objects as (label, centroid, (aabb_min, aabb_max), probability), best first.

        Filters: `label` (text), a ball (`near_world`, `radius_m`), minimum probability and
        observations, and `min_support` (see `support`). With `resolve_conflicts`, where objects of different labels lie within
        `merge_distance_m` of each other only the one with the most evidence (sum of scores) is kept.
        """
        return [
            (
                o.label,
                o.p_world.copy(),
                (o.aabb_min.copy(), o.aabb_max.copy()),
                float(o.probability),
            )
            for o in self.query_objects(
                label,
                near_world=near_world,
                radius_m=radius_m,
                min_probability=min_probability,
                min_observations=min_observations,
                min_support=min_support,
                resolve_conflicts=resolve_conflicts,
            )
        ]

    def query_objects(
        self,
        label: str | None = None,
        *,
        near_world: np.ndarray | None = None,
        radius_m: float | None = None,
        min_probability: float = 0.0,
        min_observations: int = 1,
        min_support: float = 0.0,
        resolve_conflicts: bool = True,
    ) -> list[MemoryObject]:
        """As `query` but returns the `MemoryObject`s (with ids, for `reject`)."""
        objs = [
            o
            for o in self.objects()
            if o.probability >= min_probability
            and (o.n_obs >= min_observations or o.source == "operator")
        ]
        if min_support > 0:
            objs = [o for o in objs if self.support(o) >= min_support]
        if resolve_conflicts and objs:
            objs = self._resolve(objs)
        if label is not None:
            lab = normalise_label(label)
            objs = [o for o in objs if o.label == lab]
        if near_world is not None:
            if radius_m is None:
                raise ValidationError("needs radius_m with near_world", path="radius_m")
            c = np.asarray(near_world, float).reshape(3)
            objs = [o for o in objs if np.linalg.norm(o.p_world - c) <= radius_m]
        return sorted(objs, key=lambda o: (-o.probability, o.id))

    def _resolve(self, objs: list[MemoryObject]) -> list[MemoryObject]:
        tree = cKDTree(np.array([o.p_world for o in objs]))
        evidence = np.array([o.weight if o.source == "vision" else np.inf for o in objs])
        keep = np.ones(len(objs), bool)
        for i, j in sorted(tree.query_pairs(self.merge_distance_m)):
            if objs[i].label == objs[j].label:
                continue
            loser = j if evidence[i] >= evidence[j] else i
            keep[loser] = False
        return [o for o, k in zip(objs, keep, strict=True) if k]

    def reject(self, object_id: int, reason: str = "", operator: str = "") -> MemoryObject:
        """Operator edit: mark an object a false positive (kept, flagged; excluded from queries)."""
        obj = self.get(object_id)
        obj.status = "rejected"
        obj.note = f"rejected by {operator or 'operator'}: {reason}".strip()
        return obj

    def add_part(
        self,
        label: str,
        p_world: np.ndarray,
        half_size_m: float | np.ndarray = 0.006,
        operator: str = "",
    ) -> MemoryObject:
        """Operator edit: add a part the scan missed (a false negative) at `p_world` [m]."""
        p = np.asarray(p_world, float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValidationError(f"needs a finite (3,) position, got {p_world}", path="p_world")
        if not isinstance(label, str) or not label.strip():
            raise ValidationError(f"needs a text label, got {label!r}", path="label")
        h = np.broadcast_to(np.asarray(half_size_m, float), (3,))
        obj = MemoryObject(
            id=self._next_id,
            label=normalise_label(label),
            p_world=p.copy(),
            aabb_min=p - h,
            aabb_max=p + h,
            probability=1.0,
            source="operator",
            weight=1.0,
            note=f"added by {operator or 'operator'}",
        )
        self._objects[obj.id] = obj
        self._next_id += 1
        self._tree_dirty()
        return obj

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> str:
        return json.dumps(
            {
                "rule": self.rule,
                "merge_distance_m": self.merge_distance_m,
                "iou_threshold": self.iou_threshold,
                "objects": [o.to_dict() for o in self._objects.values()],
            }
        )

    @classmethod
    def from_json(cls, text: str) -> ObjectMemory:
        d = json.loads(text)
        mem = cls(rule=d.get("rule", "distance"), merge_distance_m=d.get("merge_distance_m", 0.012),
                  iou_threshold=d.get("iou_threshold", 0.25))  # fmt: skip
        for od in d.get("objects", []):
            mem.restore(MemoryObject.from_dict(od))
        return mem

    def restore(self, obj: MemoryObject) -> None:
        """Put back an object read from storage (keeps its id)."""
        self._objects[obj.id] = obj
        self._next_id = max(self._next_id, obj.id + 1)
        self._tree_dirty()
