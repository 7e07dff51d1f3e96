"""Vectorised box utilities: IoU matrices and class-aware non-maximum suppression (numpy only).

Boxes are `(N, 4)` arrays `x1, y1, x2, y2` in pixels (x right, y down), x2 > x1, y2 > y1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["box_iou", "nms", "batched_nms", "cxcywh_to_xyxy"]


def cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    """`(N, 4)` centre / size boxes to corner boxes."""
    b = np.asarray(b, dtype=np.float64)
    half = b[:, 2:4] / 2.0
    return np.concatenate([b[:, :2] - half, b[:, :2] + half], axis=1)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`(N, M)` intersection over union of two sets of xyxy boxes."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0.0, None)
    inter = wh[..., 0] * wh[..., 1]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.5) -> np.ndarray:
    """Indices of kept boxes, highest score first (greedy NMS, one IoU row per kept box)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if boxes.shape[0] != scores.shape[0]:
        raise ValueError(
            f"boxes ({boxes.shape[0]}) and scores ({scores.shape[0]}) differ in length"
        )
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        ious = box_iou(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][ious <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def batched_nms(
    boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou_threshold: float = 0.5
) -> np.ndarray:
    """Class-aware NMS: boxes of different classes never suppress each other.

    Uses the coordinate-offset trick (each class shifted by more than the image extent) so a single
    greedy pass handles all classes.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if boxes.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    classes = np.asarray(classes).reshape(-1)
    _, cls_idx = np.unique(classes, return_inverse=True)
    offset = (boxes.max() - boxes.min() + 1.0) * cls_idx.astype(np.float64)
    return nms(boxes + offset[:, None], scores, iou_threshold)
