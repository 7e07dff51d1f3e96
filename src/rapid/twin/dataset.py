"""Labelled training / test sets in the YOLO layout, rendered from seeded random pack scenes.

`write_dataset(out_dir, scenes=..., views=..., seed=...)` renders `scenes x views` colour frames at
the camera's full resolution (640x480) with tight, occlusion-aware boxes, and writes

    out_dir/images/{train,val,test}/*.png   out_dir/labels/{train,val,test}/*.txt   out_dir/data.yaml

Training images are tiles (the four 320x240 quadrants of each frame, so the ~1 cm fasteners keep
their native pixel size at a small training resolution); val and test images are whole frames.
Test frames come from scenes whose seeds never appear in training. Test sets also get
`test_truth.json` (boxes and labels per frame) for the evaluator. Each scene is one trial of a
campaign (`rapid.campaign`): `rapid vision dataset --workers N` / `--ray` renders scenes in
parallel, and a killed render resumes from `<out>/.campaign.jsonl`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapid.perception.labels import PART_LABELS

__all__ = [
    "DatasetSummary",
    "write_dataset",
    "SceneJob",
    "render_scene",
    "write_twin_split",
    "pack_models",
    "tile_boxes",
    "render_test_frames",
    "write_mix",
]


@dataclass(frozen=True)
class DatasetSummary:
    out_dir: Path
    n_train_images: int
    n_val_images: int
    n_test_images: int
    n_boxes: dict[str, int]
    seed: int


def tile_boxes(
    boxes_xyxy: np.ndarray, x0: int, y0: int, w: int, h: int, min_keep: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes clipped to the tile (x0, y0, w, h), in tile pixels, and the kept-index array."""
    if len(boxes_xyxy) == 0:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int64)
    b = boxes_xyxy.astype(np.float64) - np.array([x0, y0, x0, y0])
    c = b.copy()
    c[:, [0, 2]] = np.clip(c[:, [0, 2]], 0, w)
    c[:, [1, 3]] = np.clip(c[:, [1, 3]], 0, h)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    carea = np.clip(c[:, 2] - c[:, 0], 0, None) * np.clip(c[:, 3] - c[:, 1], 0, None)
    keep = np.nonzero(carea >= min_keep * np.maximum(area, 1e-9))[0]
    return c[keep], keep


def _yolo_lines(boxes: np.ndarray, labels: list[str], w: int, h: int) -> str:
    lines = []
    for (x1, y1, x2, y2), lab in zip(boxes, labels, strict=True):
        cls = PART_LABELS.index(lab)
        lines.append(
            f"{cls} {(x1 + x2) / 2 / w:.6f} {(y1 + y2) / 2 / h:.6f} {(x2 - x1) / w:.6f} {(y2 - y1) / h:.6f}"
        )
    return "\n".join(lines) + ("\n" if lines else "")


def _save_png(path: Path, colour: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(colour).save(path, compress_level=1)


def render_test_frames(
    scenes: int, views: int, seed: int, progress: Callable[[int, int], None] | None = None
):
    """Yield (`SynthFrame`, scene_seed) for held-out scenes (seeds disjoint from training)."""
    from rapid.twin.synth_scene import SynthScene, random_camera_pose

    done = 0
    for s in range(scenes):
        scene_seed = 1_000_003 + seed * 7919 + s  # the test seed space; training uses < 1e6
        rng = np.random.default_rng(scene_seed)
        with SynthScene(scene_seed) as scene:
            for _ in range(views):
                frame = scene.render(random_camera_pose(rng, scene.extent_m))
                done += 1
                if progress:
                    progress(done, scenes * views)
                yield frame, scene_seed


@dataclass(frozen=True)
class SceneJob:
    """One scene of `write_dataset`, a campaign trial (`render_scene`): scene index `s` of the
    training scenes (`test=False`) or of the held-out test scenes; frames k = s * views + v with
    k % val_every == val_every - 1 go to validation (whole frames), the others to training tiles."""

    out_dir: str
    s: int
    seed: int
    views: int
    val_every: int | None
    empty_tile_keep: float = 0.25
    test: bool = False


def render_scene(job: SceneJob) -> dict:
    """Render and write one scene's frames; returns their counts (and the test truth). A pure
    function of `job`: its tiles' random drops come from the scene's own seed."""
    if job.test:
        return _render_test_scene(job)
    from rapid.twin.synth_scene import SynthScene, random_camera_pose

    out = Path(job.out_dir)
    scene_seed = job.seed * 100_003 + job.s
    rng = np.random.default_rng(scene_seed + 555)
    rng_tiles = np.random.default_rng([job.seed + 17, job.s])
    n_boxes = dict.fromkeys(PART_LABELS, 0)
    n_train = n_val = 0
    with SynthScene(scene_seed) as scene:
        for v in range(job.views):
            frame = scene.render(random_camera_pose(rng, scene.extent_m))
            H, W = frame.colour.shape[:2]
            name = f"s{scene_seed:07d}_v{v:02d}"
            k = job.s * job.views + v
            if job.val_every and k % job.val_every == job.val_every - 1:
                _save_png(out / "images" / "val" / f"{name}.png", frame.colour)
                (out / "labels" / "val" / f"{name}.txt").write_text(
                    _yolo_lines(frame.boxes_xyxy, frame.labels, W, H)
                )
                n_val += 1
                continue
            tw, th = W // 2, H // 2
            for ty in range(2):
                for tx in range(2):
                    b, keep = tile_boxes(frame.boxes_xyxy, tx * tw, ty * th, tw, th)
                    if len(keep) == 0 and rng_tiles.random() > job.empty_tile_keep:
                        continue
                    labs = [frame.labels[i] for i in keep]
                    tile = frame.colour[ty * th : (ty + 1) * th, tx * tw : (tx + 1) * tw]
                    tname = f"{name}_t{ty}{tx}"
                    _save_png(out / "images" / "train" / f"{tname}.png", tile)
                    (out / "labels" / "train" / f"{tname}.txt").write_text(
                        _yolo_lines(b, labs, tw, th)
                    )
                    for lab in labs:
                        n_boxes[lab] += 1
                    n_train += 1
    return {"train": n_train, "val": n_val, "boxes": n_boxes, "truth": []}


def _render_test_scene(job: SceneJob) -> dict:
    from rapid.twin.synth_scene import SynthScene, random_camera_pose

    out = Path(job.out_dir)
    scene_seed = 1_000_003 + job.seed * 7919 + job.s  # as `render_test_frames`
    rng = np.random.default_rng(scene_seed)
    truth = []
    with SynthScene(scene_seed) as scene:
        for v in range(job.views):
            frame = scene.render(random_camera_pose(rng, scene.extent_m))
            name = f"test_{job.s * job.views + v:05d}"
            H, W = frame.colour.shape[:2]
            _save_png(out / "images" / "test" / f"{name}.png", frame.colour)
            (out / "labels" / "test" / f"{name}.txt").write_text(
                _yolo_lines(frame.boxes_xyxy, frame.labels, W, H)
            )
            truth.append(
                {
                    "image": f"images/test/{name}.png",
                    "boxes": frame.boxes_xyxy.tolist(),
                    "labels": frame.labels,
                }
            )
    return {"train": 0, "val": 0, "boxes": {}, "truth": truth}


def write_dataset(
    out_dir: str | Path,
    scenes: int = 60,
    views: int = 6,
    seed: int = 0,
    val_frames: int = 24,
    test_scenes: int = 0,
    test_views: int = 6,
    empty_tile_keep: float = 0.25,
    progress: Callable[[int, int], None] | None = None,
    campaign: dict | None = None,
) -> DatasetSummary:
    """Render and write a YOLO dataset; see the module docstring for the layout. Each scene is
    a trial of a campaign (`rapid.campaign.run_campaign`; `campaign`: its keyword arguments,
    e.g. `workers`, `ray`, `results_path`; default serial). On a Ray cluster `out_dir` must be
    a filesystem every node mounts at the same path: the workers write the images."""
    from rapid.campaign import Trial, run_campaign

    out = Path(out_dir)
    for split in ("train", "val", "test"):
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
    val_every = max(1, math.ceil(scenes * views / max(val_frames, 1))) if val_frames else None
    where = str(out.resolve())
    trials = [
        Trial(
            f"scene/{s}", render_scene, SceneJob(where, s, seed, views, val_every, empty_tile_keep)
        )
        for s in range(scenes)
    ] + [
        Trial(f"test/{s}", render_scene, SceneJob(where, s, seed, test_views, None, test=True))
        for s in range(test_scenes)
    ]
    total = scenes * views + test_scenes * test_views
    frames = 0

    def tick(rec, trial) -> None:
        nonlocal frames
        frames += trial.config.views
        if progress:
            progress(frames, total)

    opts = {"workers": 1, "progress": False, "label": "dataset", **(campaign or {})}
    done = run_campaign(trials, on_record=tick, **opts)
    if done.failures:
        from rapid.errors import RapidError

        raise RapidError(
            f"{len(done.failures)} scene(s) failed to render: {done.failures[0].key}: "
            + done.failures[0].error.splitlines()[0]
        )
    res = done.results
    n_boxes = dict.fromkeys(PART_LABELS, 0)
    for r in res:
        for lab, n in r["boxes"].items():
            n_boxes[lab] += n
    truth = [t for r in res for t in r["truth"]]
    if test_scenes:
        (out / "test_truth.json").write_text(json.dumps(truth))
    names = "\n".join(f"  {i}: {lab}" for i, lab in enumerate(PART_LABELS))
    (out / "data.yaml").write_text(
        f"path: {out.resolve()}\ntrain: images/train\nval: images/val\n"
        + ("test: images/test\n" if test_scenes else "")
        + f"names:\n{names}\n"
    )
    return DatasetSummary(
        out, sum(r["train"] for r in res), sum(r["val"] for r in res), len(truth), n_boxes, seed
    )


def pack_models(packs: str | None):
    """The pack models of a training set's twin frames: None (the Ioniq 5), `generic` (a new
    generated pack per pack seed: sizes, cover profiles, materials and colours, fastener layouts
    and mixes all vary), `mixed` (the Ioniq 5 and generated packs in turn), or one model
    (`rapid.plan.templates.plan_for`: a template, `generic:S`, a pack or plan file)."""
    if packs is None:
        return None
    from rapid.plan.templates import ioniq5, plan_for
    from rapid.plan.templates.packs import generic_plan

    if packs == "generic":
        return generic_plan
    if packs == "mixed":
        return lambda s: ioniq5() if s % 2 == 0 else generic_plan(s)
    return plan_for(packs)


def write_twin_split(
    out_dir: str | Path,
    n_frames: int,
    seed: int,
    split: str = "train",
    tiles: bool = True,
    empty_tile_keep: float = 0.15,
    progress: Callable[[int, int], None] | None = None,
    packs: str | None = None,
) -> int:
    """Add `n_frames` twin-rendered frames (`rapid.perception.twin_frames`) to `split`, as tiles
    (training) or whole frames (val / test); returns the number of images written. `packs`: the
    pack models drawn (`pack_models`; None: the Ioniq 5 only)."""
    from rapid.twin.frames import twin_frames

    out = Path(out_dir)
    (out / "images" / split).mkdir(parents=True, exist_ok=True)
    (out / "labels" / split).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 31)
    n = 0
    for k, f in enumerate(twin_frames(n_frames, seed, plan=pack_models(packs))):
        H, W = f.colour.shape[:2]
        name = f"twin{seed:03d}_{k:05d}"
        if not tiles:
            _save_png(out / "images" / split / f"{name}.png", f.colour)
            (out / "labels" / split / f"{name}.txt").write_text(
                _yolo_lines(f.boxes_xyxy, f.labels, W, H)
            )
            n += 1
        else:
            tw, th = W // 2, H // 2
            for ty in range(2):
                for tx in range(2):
                    b, keep = tile_boxes(f.boxes_xyxy, tx * tw, ty * th, tw, th)
                    if len(keep) == 0 and rng.random() > empty_tile_keep:
                        continue
                    labs = [f.labels[i] for i in keep]
                    tile = f.colour[ty * th : (ty + 1) * th, tx * tw : (tx + 1) * tw]
                    _save_png(out / "images" / split / f"{name}_t{ty}{tx}.png", tile)
                    (out / "labels" / split / f"{name}_t{ty}{tx}.txt").write_text(
                        _yolo_lines(b, labs, tw, th)
                    )
                    n += 1
        if progress:
            progress(k + 1, n_frames)
    return n


def write_mix(
    out_yaml: str | Path,
    train: list[str],
    val: list[str],
    samples: list[tuple[str, int]] = (),
    seed: int = 0,
) -> dict[str, int]:
    """A data.yaml over images from several datasets: every image matching the `train` and `val`
    globs, plus `n` images drawn (seeded) from each `(glob, n)` of `samples` into training. The
    image lists go to `<out>.train.txt` / `<out>.val.txt` beside it (labels stay where YOLO finds
    them: `.../labels/<split>/` next to `.../images/<split>/`). Returns the images per list."""
    import glob
    import random

    from rapid.errors import ConfigError

    def matches(pattern: str) -> list[str]:
        found = sorted(str(Path(f).resolve()) for f in glob.glob(pattern))
        if not found:
            raise ConfigError(f"no image matches {pattern!r}")
        return found

    rng = random.Random(seed)
    train_files = [f for pattern in train for f in matches(pattern)]
    for pattern, n in samples:
        pool = matches(pattern)
        if not 0 < n <= len(pool):
            raise ConfigError(f"cannot draw {n} of the {len(pool)} images matching {pattern!r}")
        train_files += rng.sample(pool, n)
    val_files = [f for pattern in val for f in matches(pattern)]
    out = Path(out_yaml)
    out.parent.mkdir(parents=True, exist_ok=True)
    lists = {"train": train_files, "val": val_files}
    for split, files in lists.items():
        out.with_suffix(f".{split}.txt").write_text("\n".join(files) + "\n")
    names = "\n".join(f"  {i}: {lab}" for i, lab in enumerate(PART_LABELS))
    out.write_text(
        f"path: {out.parent.resolve()}\ntrain: {out.with_suffix('.train.txt').name}\n"
        f"val: {out.with_suffix('.val.txt').name}\nnames:\n{names}\n"
    )
    return {split: len(files) for split, files in lists.items()}
