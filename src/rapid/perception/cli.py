"""`rapid vision ...`, `rapid scan` and `rapid bench vision`.

- `rapid vision dataset -o DIR` renders a labelled YOLO training set (procedural scenes + twin frames).
- `rapid vision train DATA.yaml -o model.onnx` trains a YOLO11 with ultralytics (the `[vision-train]`
  extra; `--python` runs it in another environment that has it) and exports ONNX.
- `rapid vision detect IMAGE.png` prints the shipped detector's detections.
- `rapid bench vision` measures detection and 3D localisation on held-out twin data.

`rapid scan` picks the twin, so it lives with it (`rapid.twin.scan_cli`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

__all__ = ["register", "register_bench", "progress_bar"]


def progress_bar(description: str, total: int):
    """A rich progress bar; returns its `update(done, total)` (it stops itself when done)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()
    )
    prog.start()
    task = prog.add_task(description, total=total or None)

    def update(done: int, tot: int) -> None:
        prog.update(task, completed=done, total=tot)
        if done >= tot:
            prog.stop()

    return update


def _dataset(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from pathlib import Path

    from rapid.campaign.options import campaign_options
    from rapid.twin.dataset import pack_models, write_dataset, write_twin_split

    pack_models(args.twin_packs)  # a bad --twin-packs is one error before anything is written
    campaign = campaign_options(args, "dataset", default_path=Path(args.out) / ".campaign.jsonl")
    summary = write_dataset(args.out, scenes=args.scenes, views=args.views, seed=args.seed,
                            val_frames=args.val_frames if args.scenes else 0,
                            progress=progress_bar("procedural scenes", args.scenes * args.views),
                            campaign=campaign)  # fmt: skip
    n_twin = 0
    if args.twin_frames:
        twin_seed = args.seed + 1 if args.twin_seed is None else args.twin_seed
        val_seed = args.seed + 2 if args.twin_val_seed is None else args.twin_val_seed
        val_n = (
            max(4, args.twin_frames // 16) if args.twin_val_frames is None else args.twin_val_frames
        )
        n_twin = write_twin_split(args.out, args.twin_frames, seed=twin_seed, split="train",
                                  progress=progress_bar("twin frames", args.twin_frames),
                                  packs=args.twin_packs)  # fmt: skip
        if val_n:
            write_twin_split(args.out, val_n, seed=val_seed, split="val", tiles=args.tiled_val,
                             packs=args.twin_packs)  # fmt: skip
    print(
        f"wrote {summary.n_train_images + n_twin} training tiles ({n_twin} from the twin), "
        f"{summary.n_val_images} validation frames to {args.out} (seed {args.seed})"
    )
    print("boxes:", json.dumps(summary.n_boxes))
    return 0


def _mix(args: argparse.Namespace) -> int:
    from rapid.errors import ConfigError
    from rapid.twin.dataset import write_mix

    samples = []
    for item in args.sample:
        pattern, _, n = item.rpartition(":")
        if not pattern or not n.isdigit():
            raise ConfigError(f"--sample wants GLOB:N, got {item!r}")
        samples.append((pattern, int(n)))
    if not args.train and not samples:
        raise ConfigError("give at least one --train GLOB or --sample GLOB:N")
    if not args.val:
        raise ConfigError("give at least one --val GLOB")
    counts = write_mix(args.out, args.train, args.val, samples, seed=args.seed)
    print(f"wrote {args.out}: {counts['train']} training, {counts['val']} validation images")
    return 0


def _train(args: argparse.Namespace) -> int:
    cmd = [
        args.python or sys.executable, "-m", "rapid.perception.train", args.data, "-o", args.out,
        "--epochs", str(args.epochs), "--imgsz", str(args.imgsz), "--batch", str(args.batch),
        "--seed", str(args.seed), "--project", args.project, "--arch", args.arch,
    ]  # fmt: skip
    if args.hours:
        cmd += ["--hours", str(args.hours)]
    if args.weights:
        cmd += ["--weights", args.weights]
    if args.python is None:
        try:
            import ultralytics  # noqa: F401
        except ImportError:
            from rapid.errors import ConfigError

            raise ConfigError(
                "training needs ultralytics: pip install 'rapid-disassembly[vision-train]', "
                "or pass --python PATH of an environment that has it"
            ) from None
    env = dict(os.environ)
    src = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.call(cmd, env=env)


def _detect(args: argparse.Namespace) -> int:
    import numpy as np
    from PIL import Image

    from rapid.perception.detector import load_detector

    det = load_detector(args.backend, args.model, score_threshold=args.score)
    img = np.asarray(Image.open(args.image).convert("RGB"))
    dets = det.detect(img, args.prompt or None)
    rows = [
        {
            "label": d.label,
            "box_xyxy": [round(float(v), 1) for v in d.box_xyxy],
            "score": round(d.score, 4),
        }
        for d in dets
    ]
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['label']:>15s}  {r['score']:.3f}  {r['box_xyxy']}")
        print(f"{len(rows)} detection(s)")
    return 0


def _bench(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from rapid.perception.bench import PAPER, run_vision_bench

    if args.pack is not None:
        from rapid.plan.templates import plan_for

        plan_for(args.pack)  # a bad --pack is one error before anything renders
    pack = f", pack {args.pack}" if args.pack else ""
    print(f"rapid bench vision: {args.images} held-out twin frames, seed {args.seed}{pack}")
    from rapid.campaign.options import campaign_options

    res = run_vision_bench(args.images, args.seed, json_path=args.json, confusion_png=args.confusion,
                           scan=not args.no_scan, model=args.model, progress_factory=progress_bar,
                           campaign=campaign_options(args, "vision"), pack=args.pack)  # fmt: skip
    f = res.figures
    print(f"{'metric':<22s}{'ours':>10s}{'paper (YOLO-World X)':>24s}")
    for k in ("map50", "map50_95", "precision", "recall"):
        print(f"{k:<22s}{f[k]:>10.4f}{PAPER[k]:>24.4f}")
    print(f"{'infer_ms_median':<22s}{f['infer_ms_median']:>10.1f}")
    print(f"ground truth: {f['ground_truth']} parts (+ ignore regions, COCO iscrowd); strict, with "
          f"the {f['ground_truth_strict'] - f['ground_truth']} ignore regions of >= 12 px as parts: "
          f"map50 {f['map50_strict']:.4f}, recall {f['recall_strict']:.4f}")  # fmt: skip
    for k, v in sorted(res.per_class_ap50.items()):
        print(f"  AP50 {k:<16s}{v:>8.4f}")
    if not args.no_scan:
        for k in ("loc_err_median_mm", "loc_err_p95_mm", "duplicates", "missed", "false_positives_3d",
                  "fasteners_scored", "scan_views", "scan_s"):  # fmt: skip
            v = f[k]
            print(f"{k:<22s}{v:>10.2f}" if isinstance(v, float) else f"{k:<22s}{v:>10d}")
        b = res.baseline.get("iou_rule", {})
        print("baseline: the paper's 3D-IoU merge rule on the same detections: " + json.dumps(b))
    if res.confusion_png:
        print(f"confusion matrix: {res.confusion_png}")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    v = sub.add_parser("vision", help="the detector: datasets, training, detection")
    vs = v.add_subparsers(dest="vision_command", metavar="ACTION")
    vs.required = True
    d = vs.add_parser("dataset", help="render a labelled YOLO training set")
    d.add_argument("-o", "--out", required=True)
    d.add_argument("--scenes", type=int, default=72)
    d.add_argument("--views", type=int, default=5)
    d.add_argument("--twin-frames", type=int, default=260)
    d.add_argument("--val-frames", type=int, default=24)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument(
        "--twin-seed", type=int, default=None, help="twin frames' seed (default seed + 1)"
    )
    d.add_argument("--twin-val-frames", type=int, default=None,
                   help="twin validation frames (default twin frames / 16, at least 4)")  # fmt: skip
    d.add_argument("--twin-val-seed", type=int, default=None, help="default seed + 2")
    d.add_argument(
        "--twin-packs",
        default=None,
        help="pack models of the twin frames: generic (a generated pack per pack seed), mixed "
        "(Ioniq 5 and generated in turn), or a template / pack file (default: the Ioniq 5)",
    )
    d.add_argument("--tiled-val", action="store_true",
                   help="twin validation frames as tiles (the training scale) instead of whole frames")  # fmt: skip
    from rapid.campaign.options import add_campaign_options

    add_campaign_options(d)  # the scenes are a campaign: --workers, --ray, resume
    d.set_defaults(handler=_dataset)
    m = vs.add_parser("mix", help="a data.yaml over images of several datasets")
    m.add_argument("-o", "--out", required=True, help="data.yaml to write")
    m.add_argument("--train", action="append", default=[], metavar="GLOB", help="training images")
    m.add_argument("--sample", action="append", default=[], metavar="GLOB:N",
                   help="draw N training images among those matching GLOB (seeded)")  # fmt: skip
    m.add_argument("--val", action="append", default=[], metavar="GLOB", help="validation images")
    m.add_argument("--seed", type=int, default=0)
    m.set_defaults(handler=_mix)
    t = vs.add_parser("train", help="train a YOLO11 (ultralytics) and export ONNX")
    t.add_argument("data", help="data.yaml written by `rapid vision dataset`")
    t.add_argument("-o", "--out", required=True, help="output .onnx")
    t.add_argument("--epochs", type=int, default=40)
    t.add_argument("--hours", type=float, default=None)
    t.add_argument("--imgsz", type=int, default=320)
    t.add_argument("--batch", type=int, default=16)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--arch", default="yolo11n.yaml")
    t.add_argument("--weights", default=None, help="local .pt to continue from")
    t.add_argument("--project", default="runs/rapid-vision")
    t.add_argument("--python", default=None, help="python of an environment with ultralytics")
    t.set_defaults(handler=_train)
    x = vs.add_parser("detect", help="detect parts in an image")
    x.add_argument("image")
    x.add_argument("--prompt", action="append", help="text label to look for (repeatable)")
    x.add_argument("--backend", default="onnx", choices=["onnx", "ultralytics"])
    x.add_argument("--model", default=None)
    x.add_argument("--score", type=float, default=0.35)
    x.add_argument("--json", action="store_true")
    x.set_defaults(handler=_detect)


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    b = bench_sub.add_parser(
        "vision", help="detection mAP and scan localisation on held-out twin data"
    )
    b.add_argument("--images", type=int, default=100)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument(
        "--pack",
        default=None,
        help="the pack model: a template (ioniq5, compact_stepped, long_recessed), generic:S, or "
        "a pack description / plan file (default: the Ioniq 5)",
    )
    b.add_argument("--json", default=None)
    b.add_argument("--confusion", default="vision_confusion.png", help="confusion matrix PNG path")
    b.add_argument("--model", default=None)
    b.add_argument("--no-scan", action="store_true", help="detection only")
    from rapid.campaign.options import add_campaign_options

    add_campaign_options(b)  # the held-out packs are a campaign: --workers, --ray, resume
    b.set_defaults(handler=_bench)
