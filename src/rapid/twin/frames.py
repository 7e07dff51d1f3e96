"""Labelled frames rendered by the digital twin: training images and the held-out test set of
`rapid bench vision`.

Each frame comes from a seeded pack instance (`World.from_plan` on the Ioniq 5 template or the
plan given, the cover on or lifted off) seen by the twin's camera with its sensor model from a random pose over the pack.
Boxes come from the renderer's segmentation, which is ground truth: this module is a dataset and
benchmark tool, never used by the robot's own code. A part is labelled when it has a detector class
(`PartTruth.class_label`), at least `min_pixels` visible pixels, and its visible box spans at
least `min_visible_fraction` of the part's projected size: along both image axes for the round
parts (a sliver cut by the image border is no nut or screw yet), along the longer one for the long
parts (busbars, covers). Parts in view that miss either bound are the frame's ignore regions (the
benchmark reads them as COCO's `iscrowd`: detecting them is neither right nor wrong), and training
labels leave them out.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.plan.pack_cell import cell_for_plan
from rapid.plan.templates import template
from rapid.twin.camera import TwinCamera
from rapid.twin.world import World

__all__ = ["TwinFrame", "twin_frames", "random_pack_view", "MIN_LABEL_PIXELS", "ELONGATED_LABELS"]


MIN_LABEL_PIXELS = 12
"""Visible pixels a part needs to be labelled (fewer: an ignore region)."""

ELONGATED_LABELS = frozenset({"busbar", "orange cover"})
"""Classes whose visible extent is judged along the longer image axis only."""


@dataclass(frozen=True)
class TwinFrame:
    """colour (H, W, 3) uint8; depth_m (H, W) float32 (sensor model applied); boxes_xyxy (K, 4)
    edge-convention px; labels; T_world_camera; part_ids of the boxes; the pack seed; the ignore
    regions (parts in view too little of which is visible): boxes, labels and visible pixels."""

    colour: np.ndarray
    depth_m: np.ndarray
    boxes_xyxy: np.ndarray
    labels: list[str]
    part_ids: list[str]
    T_world_camera: np.ndarray
    seed: int
    ignore_boxes_xyxy: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    ignore_labels: list[str] = field(default_factory=list)
    ignore_pixels: list[int] = field(default_factory=list)


def random_pack_view(
    spec: CellSpec,
    rng: np.random.Generator,
    *,
    height_m: tuple[float, float] = (0.32, 0.56),
    max_tilt_rad: float = math.radians(22.0),
    edge_bias: float = 0.7,
    surface_z=None,
) -> np.ndarray:
    """A random `T_world_camera` looking down at the pack (biased to the fastener-rich rim),
    `height_m` above the point it looks at: on the pack's top (`spec.battery.size_m[2]`), or at
    `surface_z(x, y)` there (a pack description's cover profile; None off the pack)."""
    L, W, H = spec.battery.size_m
    if rng.random() < edge_bias:  # the perimeter flange, where the cover fasteners are
        side = int(rng.integers(4))
        t = rng.uniform(-0.5, 0.5)
        d = rng.uniform(-0.06, 0.02)
        x, y = {
            0: (t * L, W / 2 + d),
            1: (t * L, -W / 2 - d),
            2: (L / 2 + d, t * W),
            3: (-L / 2 - d, t * W),
        }[side]
    else:
        x, y = rng.uniform(-L / 2, L / 2), rng.uniform(-W / 2, W / 2)
    h = rng.uniform(*height_m)
    tilt = rng.uniform(0, max_tilt_rad)
    az = rng.uniform(0, 2 * math.pi)
    z_axis = np.array(
        [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)]
    )
    z = surface_z(float(x), float(y)) if surface_z is not None else None
    target = np.array([x, y, H if z is None else z])
    eye = target - z_axis * (h / math.cos(tilt))
    yaw = rng.uniform(0, 2 * math.pi)
    up = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    x_axis = np.cross(up, z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    T_b = np.eye(4)
    T_b[:3, 0], T_b[:3, 1], T_b[:3, 2], T_b[:3, 3] = x_axis, y_axis, z_axis, eye
    return spec.T_world_battery() @ T_b


def _boxes(view, truth, T_world_camera, intrinsics, min_pixels: int, min_frac: float):
    """(boxes, labels, part ids) of the labelled parts and (boxes, labels, pixels) of the
    ignore regions of one rendered view."""
    seg = view.segmentation
    owners = view.owners
    boxes, labels, pids = [], [], []
    ign_boxes, ign_labels, ign_pixels = [], [], []
    T_cw = np.linalg.inv(T_world_camera)
    counts = np.bincount(seg[seg >= 0].ravel(), minlength=len(owners))
    for i, owner in enumerate(owners):
        if not owner.startswith("part:") or counts[i] == 0:
            continue
        pid = owner[5:]
        part = truth.parts.get(pid)
        if part is None or part.class_label is None or not part.present:
            continue
        vs, us = np.nonzero(seg == i)
        box = np.array([us.min(), vs.min(), us.max() + 1, vs.max() + 1], dtype=np.float64)
        pc = T_cw[:3, :3] @ part.p_world + T_cw[:3, 3]
        if pc[2] <= 0.05:
            continue
        size_px = 2.0 * intrinsics.fx * float(part.appearance.radius_m) / pc[2]
        w, h = box[2] - box[0], box[3] - box[1]
        extent = max(w, h) if part.class_label in ELONGATED_LABELS else min(w, h)
        if counts[i] >= min_pixels and extent >= min_frac * size_px:
            boxes.append(box)
            labels.append(part.class_label)
            pids.append(pid)
        else:
            ign_boxes.append(box)
            ign_labels.append(part.class_label)
            ign_pixels.append(int(counts[i]))
    return (
        (np.array(boxes) if boxes else np.zeros((0, 4))),
        labels,
        pids,
        (np.array(ign_boxes) if ign_boxes else np.zeros((0, 4))),
        ign_labels,
        ign_pixels,
    )


def twin_frames(
    n_frames: int,
    seed: int,
    *,
    spec: CellSpec | None = None,
    views_per_pack: int = 8,
    cover_off_fraction: float = 0.35,
    min_pixels: int = MIN_LABEL_PIXELS,
    min_visible_fraction: float = 0.6,
    first_pack: int = 0,
    plan=None,
) -> Iterator[TwinFrame]:
    """Yield `n_frames` labelled twin frames from packs seeded `seed * 1000 + k`, k from
    `first_pack` (each pack's frames depend on (seed, k) only: a campaign renders packs apart).
    `plan`: the pack model (default: the Ioniq 5 template), or a function of the pack seed giving
    each pack its own model (e.g. `lambda s: generic_plan(s)`: a new generated pack, cover
    material and layout per pack, for training sets wider than one pack); the views follow each
    pack's outline."""
    base = spec or CellSpec.default()
    fixed = None if callable(plan) else (plan if plan is not None else template("ioniq5", base))
    done = 0
    pack = first_pack
    while done < n_frames:
        pack_seed = seed * 1000 + pack
        rng = np.random.default_rng([seed, pack, 99])
        plan_k = fixed if fixed is not None else plan(pack_seed)
        spec = cell_for_plan(base, plan_k)
        world = World.from_plan(spec, plan_k, seed=pack_seed)
        if rng.random() < cover_off_fraction:
            world.remove_cover(force=True)
        pk = plan_k.pack
        # a profiled cover (a flange or panels of their own height): look from above the surface
        profiled = pk is not None and (pk.cover.flange_z_m is not None or pk.cover.panels)
        surface = pk.surface_z if profiled else None
        with TwinCamera(spec, world, seed=pack_seed) as cam:
            truth = world.ground_truth()
            for _ in range(min(views_per_pack, n_frames - done)):
                T = random_pack_view(spec, rng, surface_z=surface)
                cap = cam.render_truth_from(T)
                boxes, labels, pids, ign_boxes, ign_labels, ign_pixels = _boxes(
                    cap.view, truth, T, cam.intrinsics, min_pixels, min_visible_fraction
                )
                colour = cap.view.color
                if cam.color_noise_std > 0:
                    noise = rng.normal(0.0, cam.color_noise_std, colour.shape)
                    colour = np.clip(np.rint(colour + noise), 0, 255).astype(np.uint8)
                yield TwinFrame(
                    colour, cap.sensor.depth_m, boxes, labels, pids, T, pack_seed,
                    ign_boxes, ign_labels, ign_pixels,
                )  # fmt: skip
                done += 1
        pack += 1
