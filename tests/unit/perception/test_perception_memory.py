"""Object memory: merge and split cases, both association rules, operator edits, persistence."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.errors import ValidationError
from rapid.perception.lifting import Detection3D
from rapid.perception.memory import ObjectMemory, aabb_iou


def _det(
    label: str, p, half: float = 0.006, score: float = 0.8, rng=None, n_pts: int = 30
) -> Detection3D:
    p = np.asarray(p, float)
    rng = rng or np.random.default_rng(0)
    pts = p + rng.uniform(-half, half, (n_pts, 3)) * [1, 1, 0.2]
    return Detection3D(label, p, p - half, p + half, score, n_pts, pts)


def test_views_of_one_fastener_merge_and_neighbours_stay_apart() -> None:
    rng = np.random.default_rng(1)
    mem = ObjectMemory()
    truth = np.array([[0.0, 0.0, 0.8], [0.035, 0.0, 0.8], [0.0, 0.04, 0.8]])
    for _view in range(6):
        for p in truth:
            mem.add(_det("nut", p + rng.normal(0, 0.0015, 3), rng=rng))
    objs = mem.objects()
    assert len(objs) == 3
    assert all(o.n_obs == 6 for o in objs)
    got = np.array(sorted((o.p_world for o in objs), key=lambda p: (p[0], p[1])))
    want = np.array(sorted(truth, key=lambda p: (p[0], p[1])))
    assert np.abs(got - want).max() < 0.002  # the fused centroid averages the noise down


def test_different_labels_never_merge_but_conflicts_resolve_to_the_stronger() -> None:
    mem = ObjectMemory()
    for _ in range(4):
        mem.add(_det("screw", [0.2, 0.1, 0.8], score=0.9))
    mem.add(_det("interior screw", [0.2005, 0.1, 0.8], score=0.4))
    assert len(mem.objects()) == 2  # stored apart (labels never merge)
    q = mem.query()
    assert [x[0] for x in q] == ["screw"]  # the weaker, conflicting label is not returned
    assert len(mem.query(resolve_conflicts=False)) == 2


def test_iou_rule_splits_small_fasteners_under_depth_noise_distance_rule_does_not() -> None:
    """The paper's 3D-IoU rule on ~1 cm parts: a few mm of noise drops the IoU under tau."""
    rng = np.random.default_rng(7)
    iou_mem = ObjectMemory(rule="iou", iou_threshold=0.25)
    dist_mem = ObjectMemory(rule="distance")
    p = np.array([0.5, 0.5, 0.8])
    for _ in range(10):
        d = _det("screw", p + rng.normal(0, 0.003, 3), half=0.005, rng=rng)
        iou_mem.add(d)
        dist_mem.add(d)
    assert len(dist_mem.objects()) == 1
    assert len(iou_mem.objects()) > 1  # duplicates: the failure the paper's operators fixed by hand


def test_iou_rule_merges_identical_boxes_and_aabb_iou_values() -> None:
    a0, a1 = np.zeros(3), np.ones(3)
    assert aabb_iou(a0, a1, a0, a1) == pytest.approx(1.0)
    assert aabb_iou(a0, a1, a0 + [0.5, 0, 0], a1 + [0.5, 0, 0]) == pytest.approx(1 / 3)
    assert aabb_iou(a0, a1, a0 + 2, a1 + 2) == 0.0
    mem = ObjectMemory(rule="iou")
    mem.add(_det("bolt", [0, 0, 0.8], half=0.01))
    mem.add(_det("bolt", [0.001, 0, 0.8], half=0.01))
    assert len(mem.objects()) == 1


def test_point_overlap_merges_a_large_part_whose_centroid_moves() -> None:
    mem = ObjectMemory(merge_distance_m=0.01, overlap_radius_m=0.004, overlap_fraction=0.3)
    rng = np.random.default_rng(2)
    bar = np.column_stack([np.linspace(0, 0.09, 200), np.zeros(200), np.full(200, 0.8)])
    first = bar[:120]  # two views see different ends of one busbar
    second = bar[80:]
    for pts in (first, second):
        c = pts.mean(axis=0)
        mem.add(
            Detection3D(
                "busbar",
                c,
                pts.min(0),
                pts.max(0),
                0.9,
                len(pts),
                pts[rng.permutation(len(pts))[:64]],
            )
        )
    assert len(mem.objects()) == 1


def test_operator_reject_and_add_part() -> None:
    mem = ObjectMemory()
    fp = mem.add(_det("nut", [0.1, 0.1, 0.8]))
    mem.reject(fp.id, reason="a stud, not a nut", operator="ana")
    assert mem.query() == []
    again = mem.add(_det("nut", [0.1005, 0.1, 0.8]))  # seen again: stays rejected, no resurrection
    assert again.id == fp.id and again.status == "rejected" and mem.query() == []
    added = mem.add_part("screw", [0.3, 0.2, 0.81], operator="ana")
    q = mem.query("screw")
    assert len(q) == 1 and q[0][3] == 1.0 and np.allclose(q[0][1], [0.3, 0.2, 0.81])
    moved = mem.add(_det("screw", [0.305, 0.2, 0.81]))
    assert moved.id == added.id and np.allclose(
        moved.p_world, [0.3, 0.2, 0.81]
    )  # not moved by vision
    with pytest.raises(ValidationError, match="p_world"):
        mem.add_part("screw", [0.0, np.nan, 0.0])
    with pytest.raises(ValidationError, match="object_id"):
        mem.reject(999)


def test_query_filters_and_json_round_trip() -> None:
    mem = ObjectMemory()
    mem.add(_det("nut", [0, 0, 0.8], score=0.9))
    mem.add(_det("nut", [0.2, 0, 0.8], score=0.3))
    mem.add(_det("screw", [0.4, 0, 0.8], score=0.7))
    assert len(mem.query(min_probability=0.5)) == 2
    assert len(mem.query("nut")) == 2
    near = mem.query(near_world=[0.21, 0, 0.8], radius_m=0.05)
    assert len(near) == 1 and near[0][3] == pytest.approx(0.3)
    back = ObjectMemory.from_json(mem.to_json())
    assert [(o.id, o.label) for o in back.objects()] == [(o.id, o.label) for o in mem.objects()]
    assert back.add(_det("screw", [0.9, 0, 0.8])).id == 4  # ids continue after a reload
    with pytest.raises(ValidationError, match="rule"):
        ObjectMemory(rule="nearest")  # type: ignore[arg-type]


def test_support_flags_one_off_detections_among_many_views() -> None:
    from rapid.cell.spec import CameraIntrinsics

    K = CameraIntrinsics()
    mem = ObjectMemory()
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down from 0.45 m above the parts
    T[:3, 3] = [0.0, 0.0, 1.25]
    real = np.array([0.02, 0.01, 0.8])
    for k in range(5):
        mem.note_view(T, K)
        mem.add(_det("screw", real, score=0.9))
        if k == 2:
            mem.add(_det("screw", [-0.05, 0.03, 0.77], score=0.6))  # a ghost, seen once
    assert len(mem.query()) == 2
    kept = mem.query(min_support=0.5)
    assert len(kept) == 1 and np.allclose(kept[0][1], real)
