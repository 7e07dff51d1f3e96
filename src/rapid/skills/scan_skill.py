"""The scan skill: views over the pack, detect, lift, merge in the object memory, register.

Uses the perception package's pieces (`rapid.perception.scan` views and loop, `lifting`, `memory`,
`registration`, `pipeline.save_memory`); the detector is the shipped model when one is installed,
else the classical `MetalHeadDetector`. Fasteners are registered by position (every fastener label
maps to one class): each plan fastener matched to a memory object gets the object's centroid as
its pose (`battery` frame, source = vision) and the detection row as its evidence. Motions go
through the cell (their planned durations count as cell time).
"""

from __future__ import annotations

import numpy as np

from rapid.geometry import Pose, invert
from rapid.skills.detect import FASTENER, MetalHeadDetector
from rapid.skills.results import ScanResult

__all__ = ["scan", "default_detector"]


def default_detector():
    """The shipped model (`rapid.perception.load_detector`) if installed, else the classical one."""
    try:
        from rapid.perception.detector import load_detector

        det = load_detector("onnx")
        return det, "onnx"
    except Exception:  # noqa: BLE001 - no model installed / no runtime: the classical detector
        return MetalHeadDetector(), "metal-head"


class _AsFastener:
    """Wraps a detector so that every fastener class comes out as `fastener`."""

    def __init__(self, inner) -> None:
        from rapid.perception.labels import FASTENER_LABELS

        self.inner = inner
        self.vocabulary = (FASTENER,)
        self._labels = FASTENER_LABELS | {FASTENER}

    def detect(self, colour, prompts=None, score_threshold=None):
        from rapid.perception.detector import Detection2D
        from rapid.perception.labels import normalise_label

        out = []
        for d in self.inner.detect(colour, None, score_threshold):
            if normalise_label(d.label) in self._labels:
                out.append(Detection2D(FASTENER, d.box_xyxy, d.score))
        return out


def _free_views(cell, views) -> tuple[list, int]:
    """The scan's views with the configurations the cell moves to: at the same TCP pose (the
    same camera pose), the candidate the collision model accepts that is quickest to reach from
    the previous view (gantry-only and arm-only phases) and occludes the image no more than the
    planned one (`arm_in_view`), preferring one reached by straight segments
    (`CellMotion.direct_route_ok`: a detour costs a search and cell time); without any free one
    the view is left out. Returns (views, how
    many were left out)."""
    from dataclasses import replace

    from rapid.kinematics.fk import fk_tcp
    from rapid.perception.scan import arm_in_view

    motion = cell.motion()
    out, refused = [], 0
    q_prev = cell.arm.joint_positions()
    for view in views:
        planned = view.q
        occlusion = arm_in_view(cell.spec, planned, view.T_world_camera)
        res = cell.ik().solve(fk_tcp(cell.spec, planned), q_prev)
        chosen = None
        prefer_direct = motion.config_ok(q_prev, resting=False)
        for i in motion.order(res, q_prev) if len(res) else ():
            q = res.q[i]
            if motion.config_ok(q, resting=False) and (
                arm_in_view(cell.spec, q, view.T_world_camera) <= occlusion + 1e-9
            ):
                if not prefer_direct or motion.direct_route_ok(q_prev, q):
                    chosen = q
                    break
                if chosen is None:
                    chosen = q  # free, but reached only by a detour: kept if none is direct
        if chosen is None and motion.config_ok(planned, resting=False):
            chosen = planned
        if chosen is None:
            refused += 1
            continue
        out.append(replace(view, q=chosen))
        q_prev = chosen
    return out, refused


def scan(
    session,
    *,
    region=None,
    step: str | None = None,
    parts: list[str] | None = None,
    height_m: float = 0.40,
) -> ScanResult:
    """Scan `region` (x_min, y_min, x_max, y_max in `battery` [m]; default: around the plan's
    fasteners of `parts` (of any step) or else of `step`, else the whole top) and register the
    fasteners seen; `step` names the scan in its `skill.scan.done` event."""
    from rapid.perception.memory import ObjectMemory
    from rapid.perception.pipeline import save_memory
    from rapid.perception.registration import NominalPart, Observed, register
    from rapid.perception.scan import plan_scan_path, run_scan, scan_camera_poses

    cell, store, spec = session.cell, session.store, session.spec
    if cell.camera is None:
        raise RuntimeError("this cell has no camera to scan with")
    plan_id = session._pid()
    parts = [
        p
        for p in store.parts(plan_id, step=None if parts is not None else step)
        if p.part.is_fastener
        and p.pose is not None
        and p.state.value != "removed"
        and (parts is None or p.id in parts)
    ]
    T_wb = spec.T_world_battery()
    if region is None and parts:
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in parts])
        m = 0.06
        region = (xy[:, 0].min() - m, xy[:, 1].min() - m, xy[:, 0].max() + m, xy[:, 1].max() + m)
    rb = None if region is None else (region[0], region[2], region[1], region[3])
    poses = scan_camera_poses(spec, height_m=height_m, region_battery=rb)
    views, skipped = plan_scan_path(spec, poses, cell.arm.joint_positions())
    if cell.motion_mode == "planned":
        views, refused = _free_views(cell, views)
        skipped += refused
    inner, name = default_detector()
    detector = _AsFastener(inner)
    memory = ObjectMemory(rule="distance", merge_distance_m=0.012)

    class _Cam:
        def capture(self_inner):
            f = cell.camera.capture()
            cell.clock.add(1.0 / 30.0, "camera")
            memory.note_view(f.T_world_camera, f.intrinsics)
            return f

    def move_to(q):
        import contextlib

        from rapid.errors import PlanningError

        session.control.checkpoint()
        # no checked route there: the frame is taken where the arm is (its own pose)
        with contextlib.suppress(PlanningError):
            cell.move_to_joints(q, label="scan view")

    res = run_scan(_Cam(), move_to, views, detector, memory=memory)
    objs = memory.query_objects(min_support=0.34)
    nominal = [NominalPart(p.id, FASTENER, (T_wb @ p.pose.matrix())[:3, 3]) for p in parts]
    observed = [Observed(o.id, FASTENER, o.p_world, o.probability) for o in objs]
    reg = register(nominal, observed, max_match_m=0.02)
    run = session.run_id
    by_obj = {m.object_id: m.part_id for m in reg.matches}
    det_ids = save_memory(store, memory, plan_id=plan_id, run_id=run, matches=by_obj)
    det_of = dict(zip([o.id for o in memory.objects(include_rejected=True)], det_ids, strict=True))
    T_bw = invert(T_wb)
    registered = []
    for m in reg.matches:
        sp = store.part(m.part_id, plan_id)
        T = T_wb @ sp.pose.matrix()
        T[:3, 3] = m.p_world
        store.register_part(m.part_id, Pose.from_matrix(T_bw @ T), source="vision",
                            confidence=float(np.clip(m.probability, 0, 1)),
                            detection_id=det_of.get(m.object_id), plan_id=plan_id, run_id=run,
                            actor="scan")  # fmt: skip
        registered.append(m.part_id)
    # `parts`: the fasteners this scan looked for (a resumed job does not scan them again)
    store.append_event("skill.scan.done", {"detector": name, "views": res.views,
                       "registered": len(registered), "missed": reg.missed,
                       "offset_m": [float(v) for v in reg.offset_m],
                       "step": step, "parts": [p.id for p in parts]},
                       plan_id=plan_id, run_id=run, actor="scan")  # fmt: skip
    return ScanResult(
        detections=len(det_ids),
        registered=tuple(registered),
        unseen=tuple(reg.missed),
        unmatched=len(reg.false_positives),
        views=res.views,
        registration_offset_m=tuple(float(v) for v in reg.offset_m),
        notes=[f"detector: {name}", f"unreachable views: {skipped}"],
    )
