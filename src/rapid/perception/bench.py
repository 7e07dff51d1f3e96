"""`rapid bench vision`: detection metrics on a held-out twin test set, and a full scan's 3D error.

Detection: `images` frames rendered by the twin from pack seeds never used for training
(`twin_frames(seed=1000 + seed)`), the shipped detector at a low score threshold for the AP curves
and at the operating threshold for precision / recall / the confusion matrix; inference time per
640x480 frame (median). Parts in view too little of which is visible (`rapid.perception.
twin_frames`) are ignore regions, as COCO's `iscrowd`; the `*_strict` figures score those with at
least 12 visible pixels as ground truth instead.

`pack` (`--pack`): the pack model the frames and the scan are of (a template name such as
`compact_stepped`, `generic:S`, a pack description or plan file: `rapid.plan.templates.plan_for`);
default the Ioniq 5. The detector is the same shipped model whichever the pack.

Scan: `twin_scan` over an Ioniq 5 pack (or `pack`) (seeded placement and registration error, the full sensor
model), then the fused objects against the twin's truth (per label, Hungarian assignment gated at
15 mm): localisation error of the fasteners (median, p95), duplicates (extra objects of a truth part's
label within 30 mm of it), misses (visible truth parts with no object), false positives. The same
lifted detections also go through the paper's 3D-IoU merge rule (the baseline), measured in the same
run. This module reads the twin's ground truth: it is a benchmark, not robot code.
"""

from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from rapid.perception.labels import FASTENER_LABELS

__all__ = [
    "VisionBenchResult",
    "run_detection_bench",
    "score_memory",
    "run_vision_bench",
    "DetectionChunk",
    "detect_chunk",
]

PAPER = {"map50": 0.9757, "map50_95": 0.7625, "precision": 0.9206, "recall": 0.9673}


@dataclass
class VisionBenchResult:
    figures: dict
    per_class_ap50: dict
    confusion_png: str | None = None
    baseline: dict = field(default_factory=dict)


VIEWS_PER_PACK = 8
"""Frames per twin pack of the held-out set (`twin_frames`' default): one pack is one trial."""


@dataclass(frozen=True)
class DetectionChunk:
    """A campaign trial of the detection bench: the held-out frames of pack `pack`
    (`twin_frames(n_frames, seed, first_pack=pack)`), detected by the ONNX model `model` (None:
    the shipped one) at the score threshold `load_threshold` it is loaded with; `layout`: the
    pack model (`plan_for`; None: the Ioniq 5)."""

    seed: int
    pack: int
    n_frames: int
    model: str | None
    load_threshold: float
    layout: str | None = None


@functools.lru_cache(maxsize=4)
def _bench_plan(layout: str | None):
    if layout is None:
        return None
    from rapid.plan.templates import plan_for

    return plan_for(layout)


@functools.lru_cache(maxsize=2)
def _detector(model: str | None, load_threshold: float):
    # one ONNX session per worker process and model, not one per trial
    from rapid.perception.detector import load_detector

    return load_detector("onnx", model, score_threshold=load_threshold)


def detect_chunk(chunk: DetectionChunk) -> dict:
    """Render the chunk's frames and detect (score threshold 0.001, for the AP curves); per
    frame the truth, the ignore regions and the detections as lists, and the inference time."""
    from rapid.twin.frames import MIN_LABEL_PIXELS, twin_frames

    det = _detector(chunk.model, chunk.load_threshold)
    frames = []
    plan = _bench_plan(chunk.layout)
    for f in twin_frames(chunk.n_frames, chunk.seed, first_pack=chunk.pack, plan=plan):
        t0 = time.perf_counter()
        dets = det.detect(f.colour, None, score_threshold=0.001)
        infer_ms = (time.perf_counter() - t0) * 1e3
        frames.append(
            {
                "gt_boxes": f.boxes_xyxy.reshape(-1, 4).tolist(),
                "gt_labels": list(f.labels),
                "det_boxes": [list(map(float, d.box_xyxy)) for d in dets],
                "det_labels": [d.label for d in dets],
                "det_scores": [float(d.score) for d in dets],
                "ignore_boxes": f.ignore_boxes_xyxy.reshape(-1, 4).tolist(),
                "ignore_labels": list(f.ignore_labels),
                "ignore_big": [i for i, n in enumerate(f.ignore_pixels) if n >= MIN_LABEL_PIXELS],
                "infer_ms": infer_ms,
            }
        )
    return {"frames": frames}


def run_detection_bench(
    detector,
    n_images: int,
    seed: int,
    score_threshold: float = 0.35,
    progress=None,
    strict: bool = False,
    campaign: dict | None = None,
    pack: str | None = None,
):
    """Detection metrics on `n_images` held-out twin frames; returns (DetectionMetrics, infer_ms),
    and with `strict` also the metrics with the frames' ignore regions of at least the labelling's
    12 visible pixels scored as ground truth: (metrics, infer_ms, strict_metrics). Each twin pack
    (`VIEWS_PER_PACK` frames) is a campaign trial (`campaign`: `run_campaign` keyword
    arguments; default serial); the workers load `detector`'s ONNX model (`detector.path`) at
    its score threshold."""
    from rapid.campaign import Trial, run_campaign
    from rapid.perception.evaluation import ImageEval, evaluate

    model, load_threshold = str(detector.path), float(detector.score_threshold)
    trials = [
        Trial(
            f"pack/{k}",
            detect_chunk,
            DetectionChunk(
                1000 + seed,
                k,
                min(VIEWS_PER_PACK, n_images - k * VIEWS_PER_PACK),
                model,
                load_threshold,
                pack,
            ),
        )
        for k in range(math.ceil(n_images / VIEWS_PER_PACK))
    ]
    frames_done = 0

    def tick(rec, trial) -> None:
        nonlocal frames_done
        frames_done += trial.config.n_frames
        if progress:
            progress(frames_done, n_images)

    opts = {"workers": 1, "progress": False, "label": "vision", **(campaign or {})}
    done = run_campaign(trials, on_record=tick, **opts)
    if done.failures:
        from rapid.errors import RapidError

        f = done.failures[0]
        raise RapidError(f"detection bench: {f.key} failed: {f.error.splitlines()[0]}")
    images, strict_images, times = [], [], []
    for r in done.results:
        for f in r["frames"]:
            gt = np.array(f["gt_boxes"], dtype=float).reshape(-1, 4)
            det_boxes = np.array(f["det_boxes"], dtype=float).reshape(-1, 4)
            det_scores = np.array(f["det_scores"], dtype=float)
            ign = np.array(f["ignore_boxes"], dtype=float).reshape(-1, 4)
            times.append(f["infer_ms"])
            images.append(
                ImageEval(
                    gt,
                    f["gt_labels"],
                    det_boxes,
                    f["det_labels"],
                    det_scores,
                    ign,
                    f["ignore_labels"],
                )
            )
            big = f["ignore_big"]
            strict_images.append(
                ImageEval(
                    np.concatenate([gt, ign[big].reshape(-1, 4)]),
                    f["gt_labels"] + [f["ignore_labels"][i] for i in big],
                    det_boxes,
                    f["det_labels"],
                    det_scores,
                )
            )
    vocabulary = list(detector.vocabulary)
    metrics = evaluate(images, vocabulary, score_threshold=score_threshold)
    if strict:
        return metrics, times, evaluate(strict_images, vocabulary, score_threshold=score_threshold)
    return metrics, times


def score_memory(
    objects,
    truth,
    labels,
    *,
    visible: set[str] | None = None,
    gate_m: float = 0.015,
    dup_m: float = 0.03,
) -> dict:
    """Fused objects against the truth's parts that the scan saw (`visible`: part ids with pixels
    in at least one frame; None: every present part not under the cover): errors, duplicates,
    misses, false positives."""
    parts = [
        p
        for p in truth.parts.values()
        if p.present
        and not p.under_cover
        and p.class_label in labels
        and (visible is None or p.part_id in visible)
    ]
    errs, dup, missed, fps = [], 0, 0, 0
    per_label = {}
    for lab in sorted(set(labels)):
        P = [p for p in parts if p.class_label == lab]
        objs = [o for o in objects if o.label == lab]
        if not P and not objs:
            continue
        matched_o: set[int] = set()
        matched_p: set[int] = set()
        if P and objs:
            C = np.linalg.norm(
                np.array([p.p_world for p in P])[:, None]
                - np.array([o.p_world for o in objs])[None],
                axis=2,
            )
            r, c = linear_sum_assignment(np.where(gate_m >= C, C, 1e6))
            for i, j in zip(r, c, strict=True):
                if C[i, j] <= gate_m:
                    matched_p.add(i)
                    matched_o.add(j)
                    if lab in FASTENER_LABELS:
                        errs.append(C[i, j])
        d = f = 0
        for j, o in enumerate(objs):
            if j in matched_o:
                continue
            near = [np.linalg.norm(p.p_world - o.p_world) for p in P]
            if near and min(near) <= dup_m:
                d += 1
            else:
                f += 1
        m = len(P) - len(matched_p)
        per_label[lab] = {
            "truth": len(P),
            "found": len(matched_p),
            "missed": m,
            "duplicates": d,
            "false_positives": f,
        }
        dup += d
        fps += f
        missed += m
    e = np.array(errs) * 1e3
    return {
        "loc_err_median_mm": float(np.median(e)) if e.size else float("nan"),
        "loc_err_p95_mm": float(np.percentile(e, 95)) if e.size else float("nan"),
        "duplicates": int(dup),
        "missed": int(missed),
        "false_positives": int(fps),
        "fasteners_scored": int(e.size),
        "per_label": per_label,
    }


def run_vision_bench(
    n_images: int = 100,
    seed: int = 0,
    *,
    json_path: str | None = None,
    confusion_png: str | None = "vision_confusion.png",
    scan: bool = True,
    model: str | None = None,
    progress_factory=None,
    region_battery: tuple[float, float, float, float] | None = None,
    campaign: dict | None = None,
    pack: str | None = None,
) -> VisionBenchResult:
    """Detection on `n_images` held-out frames (its packs a campaign: `campaign`), then one
    scan (serial)."""
    from rapid.perception.detector import load_detector
    from rapid.perception.evaluation import write_confusion_png
    from rapid.perception.memory import ObjectMemory
    from rapid.perception.pipeline import ScanSettings

    settings = ScanSettings(region_battery=region_battery)
    det = load_detector("onnx", model, score_threshold=settings.score_threshold)
    prog = progress_factory("held-out twin frames", n_images) if progress_factory else None
    metrics, times, strict = run_detection_bench(
        det,
        n_images,
        seed,
        settings.score_threshold,
        prog,
        strict=True,
        campaign=campaign,
        pack=pack,
    )
    figures = {
        "seed": seed,
        "images": n_images,
        "map50": metrics.map50,
        "map50_95": metrics.map50_95,
        "precision": metrics.precision,
        "recall": metrics.recall,
        "ground_truth": metrics.n_gt,
        "map50_strict": strict.map50,
        "recall_strict": strict.recall,
        "ground_truth_strict": strict.n_gt,
        "infer_ms_median": float(np.median(times)) if times else float("nan"),
        "model": str(det.path.name),
        "pack": pack or "ioniq5",
    }
    png = None
    if confusion_png:
        png = str(write_confusion_png(metrics, confusion_png))
    baseline = {}
    if scan:
        # Record lifted detections so the paper's IoU rule can fuse the very same evidence.
        recorded: list = []

        class _Recording(ObjectMemory):
            def add(self, det3d):
                recorded.append(det3d)
                return super().add(det3d)

        mem = _Recording(rule=settings.rule, merge_distance_m=settings.merge_distance_m)
        sprog = progress_factory("scan views", 0) if progress_factory else None
        from rapid.cell.spec import CellSpec
        from rapid.plan.pack_cell import cell_for_plan
        from rapid.plan.templates import template
        from rapid.twin.world import World

        spec = CellSpec.default()
        plan = _bench_plan(pack) or template("ioniq5", spec)
        spec = cell_for_plan(spec, plan)
        world = World.from_plan(spec, plan, seed=seed)
        from rapid.twin.camera import TwinCamera

        seen: set[str] = set()

        class _SeeingCamera:
            """The twin camera, also noting which parts each frame shows (truth, for scoring)."""

            def __init__(self, cam) -> None:
                self.cam = cam

            def capture(self):
                frame, cap = self.cam.capture_with_truth()
                seen.update(pid for pid, n in cap.view.visible_parts(min_pixels=20).items())
                return frame

        t0 = time.perf_counter()
        with TwinCamera(spec, world, seed=seed) as cam:
            from rapid.perception.pipeline import scan_pack

            report = scan_pack(
                spec,
                plan,
                _SeeingCamera(cam),
                world.set_q,
                world.q,
                detector=det,
                settings=settings,
                memory=mem,
                progress=sprog,
            )
        scan_s = time.perf_counter() - t0
        truth = world.ground_truth()
        labels = list(det.vocabulary)
        ours = score_memory(report.objects, truth, labels, visible=seen)
        figures.update(
            {k: ours[k] for k in ("loc_err_median_mm", "loc_err_p95_mm", "duplicates", "missed")}
        )
        figures.update(
            {
                "false_positives_3d": ours["false_positives"],
                "fasteners_scored": ours["fasteners_scored"],
                "scan_views": report.scan.views,
                "scan_s": scan_s,
                "registered_found": report.found,
                "registered_missed": len(report.missed),
                "registered_false_positives": len(report.false_positives),
                "pack_offset_mm": (report.registration.offset_m * 1e3).round(2).tolist(),
            }
        )
        iou_mem = ObjectMemory(rule="iou")
        iou_mem.copy_views_from(mem)  # the same views, for the support filter
        iou_mem.add_many(recorded)
        base = score_memory(
            iou_mem.query_objects(min_support=settings.min_support), truth, labels, visible=seen
        )
        no_support = score_memory(mem.query_objects(min_support=0.0), truth, labels, visible=seen)
        baseline = {
            "iou_rule": {
                k: base[k]
                for k in (
                    "loc_err_median_mm",
                    "loc_err_p95_mm",
                    "duplicates",
                    "missed",
                    "false_positives",
                )
            },
            "distance_rule_no_support_filter": {
                k: no_support[k]
                for k in (
                    "loc_err_median_mm",
                    "loc_err_p95_mm",
                    "duplicates",
                    "missed",
                    "false_positives",
                )
            },
            "per_label": ours["per_label"],
        }
    result = VisionBenchResult(figures, metrics.per_class_ap50, png, baseline)
    if json_path:
        out = {
            **figures,
            "per_class_ap50": metrics.per_class_ap50,
            "per_class_ap50_95": metrics.per_class_ap50_95,
            "confusion": metrics.confusion.tolist(),
            "labels": metrics.labels,
            "baseline": baseline,
            "paper": PAPER,
            "confusion_png": png,
        }
        Path(json_path).write_text(json.dumps(out, indent=2))
    return result
