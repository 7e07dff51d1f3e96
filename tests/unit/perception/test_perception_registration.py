"""Registration under a known pack offset, with misses and false parts; NMS basics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapid.perception.nms import batched_nms, box_iou, nms
from rapid.perception.registration import NominalPart, Observed, fit_rigid_z, register


def _grid_parts(seed: int = 0):
    rng = np.random.default_rng(seed)
    parts = []
    k = 0
    for x in np.linspace(0.2, 2.0, 12):
        for y in (-0.58, 0.58):
            lab = "nut" if k % 3 else "screw"
            parts.append(NominalPart(f"p{k}", lab, np.array([x + rng.normal(0, 0.01), y, 0.86])))
            k += 1
    return parts


@pytest.mark.parametrize(
    ("offset", "yaw_deg"), [((0.012, -0.008, 0.003), 0.0), ((-0.03, 0.02, 0.0), 0.6)]
)
def test_recovers_known_offset_with_misses_and_false_positives(offset, yaw_deg) -> None:
    rng = np.random.default_rng(4)
    nominal = _grid_parts()
    th = math.radians(yaw_deg)
    R = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    c = np.array([1.1, 0, 0])
    observed = []
    missed_truth = {"p3", "p10"}
    for i, n in enumerate(nominal):
        if n.id in missed_truth:
            continue
        p = R @ (n.p_world - c) + c + np.asarray(offset) + rng.normal(0, 0.0008, 3)
        observed.append(Observed(100 + i, n.label, p, 0.9))
    observed.append(Observed(7, "nut", np.array([0.9, 0.0, 0.86]), 0.5))  # a false positive
    res = register(nominal, observed)
    assert set(res.missed) == missed_truth
    assert res.false_positives == [7]
    assert len(res.matches) == len(nominal) - 2
    assert all(m.object_id == 100 + int(m.part_id[1:]) for m in res.matches)
    T_true = np.eye(4)
    T_true[:3, :3] = R
    T_true[:3, 3] = c + np.asarray(offset) - R @ c
    probe = np.array([1.5, 0.3, 0.86])
    moved = res.T_world_offset[:3, :3] @ probe + res.T_world_offset[:3, 3]
    assert np.linalg.norm(moved - (T_true[:3, :3] @ probe + T_true[:3, 3])) < 1.5e-3
    assert res.residual_median_m < 2e-3
    assert res.per_label["nut"]["false_positives"] == 1


def test_offset_larger_than_part_spacing_is_found_by_voting() -> None:
    nominal = [NominalPart(f"n{i}", "nut", np.array([0.1 * i, 0.0, 0.8])) for i in range(10)]
    shift = np.array([0.07, 0.0, 0.0])  # closer to the neighbour than to itself
    observed = [Observed(i, "nut", n.p_world + shift) for i, n in enumerate(nominal)]
    res = register(nominal, observed, max_match_m=0.02, estimate_rotation=False)
    assert len(res.matches) == 10 and np.allclose(res.offset_m, shift, atol=1e-9)
    assert all(m.part_id == f"n{m.object_id}" for m in res.matches)


def test_fit_rigid_z_exact() -> None:
    rng = np.random.default_rng(0)
    src = rng.uniform(-1, 1, (8, 3))
    th = 0.3
    R = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    dst = src @ R.T + [0.1, -0.2, 0.05]
    T = fit_rigid_z(src, dst)
    assert np.allclose(T[:3, :3], R) and np.allclose(T[:3, 3], [0.1, -0.2, 0.05])


def test_nms_suppresses_overlaps_within_a_class_only() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [50, 50, 60, 60], [0, 0, 10, 10.0]])
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    assert list(nms(boxes, scores, 0.5)) == [0, 2]
    assert list(batched_nms(boxes, scores, np.array([0, 0, 0, 1]), 0.5)) == [0, 2, 3]
    assert box_iou(boxes[:1], boxes[1:2])[0, 0] == pytest.approx(81 / 119)
    with pytest.raises(ValueError, match="differ"):
        nms(boxes, scores[:2])
