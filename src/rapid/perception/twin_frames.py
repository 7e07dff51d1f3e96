"""Labelled frames rendered by the digital twin (`rapid.twin`): training images and the held-out
test set of `rapid bench vision`.

Each frame comes from a seeded pack instance (`World.from_plan` on the Ioniq 5 template, the cover
on or lifted off) seen by the twin's camera with its sensor model from a random pose over the pack.
Boxes come from the renderer's segmentation, which is ground truth: this module is a dataset and
benchmark tool, never used by the robot's own code. A part is labelled when it has a detector class
(`PartTruth.class_label`), at least `min_pixels` visible pixels, and its visible box spans at
least `min_visible_fraction` of the part's projected size (parts cut by the image border are
otherwise left out, as in the training labels).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec

__all__ = ["TwinFrame", "twin_frames", "random_pack_view"]


@dataclass(frozen=True)
class TwinFrame:
    """colour (H, W, 3) uint8; depth_m (H, W) float32 (sensor model applied); boxes_xyxy (K, 4)
    edge-convention px; labels; T_world_camera; part_ids of the boxes; the pack seed."""

    colour: np.ndarray
    depth_m: np.ndarray
    boxes_xyxy: np.ndarray
    labels: list[str]
    part_ids: list[str]
    T_world_camera: np.ndarray
    seed: int


def random_pack_view(
    spec: CellSpec,
    rng: np.random.Generator,
    *,
    height_m: tuple[float, float] = (0.32, 0.56),
    max_tilt_rad: float = math.radians(22.0),
    edge_bias: float = 0.7,
) -> np.ndarray:
    """A random `T_world_camera` looking down at the pack (biased to the fastener-rich rim)."""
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
    target = np.array([x, y, H])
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
    seg = view.segmentation
    owners = view.owners
    boxes, labels, pids = [], [], []
    T_cw = np.linalg.inv(T_world_camera)
    counts = np.bincount(seg[seg >= 0].ravel(), minlength=len(owners))
    for i, owner in enumerate(owners):
        if not owner.startswith("part:") or counts[i] < min_pixels:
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
        if max(box[2] - box[0], box[3] - box[1]) < min_frac * size_px:
            continue
        boxes.append(box)
        labels.append(part.class_label)
        pids.append(pid)
    return (np.array(boxes) if boxes else np.zeros((0, 4))), labels, pids


def twin_frames(
    n_frames: int,
    seed: int,
    *,
    spec: CellSpec | None = None,
    views_per_pack: int = 8,
    cover_off_fraction: float = 0.35,
    min_pixels: int = 12,
    min_visible_fraction: float = 0.6,
) -> Iterator[TwinFrame]:
    """Yield `n_frames` labelled twin frames from packs seeded `seed * 1000 + k`."""
    from rapid.plan.templates import template
    from rapid.twin.camera import TwinCamera
    from rapid.twin.world import World

    spec = spec or CellSpec.default()
    plan = template("ioniq5", spec)
    done = 0
    pack = 0
    while done < n_frames:
        pack_seed = seed * 1000 + pack
        rng = np.random.default_rng([seed, pack, 99])
        world = World.from_plan(spec, plan, seed=pack_seed)
        if rng.random() < cover_off_fraction:
            world.remove_cover(force=True)
        with TwinCamera(spec, world, seed=pack_seed) as cam:
            truth = world.ground_truth()
            for _ in range(min(views_per_pack, n_frames - done)):
                T = random_pack_view(spec, rng)
                cap = cam.render_truth_from(T)
                boxes, labels, pids = _boxes(
                    cap.view, truth, T, cam.intrinsics, min_pixels, min_visible_fraction
                )
                colour = cap.view.color
                if cam.color_noise_std > 0:
                    noise = rng.normal(0.0, cam.color_noise_std, colour.shape)
                    colour = np.clip(np.rint(colour + noise), 0, 255).astype(np.uint8)
                yield TwinFrame(colour, cap.sensor.depth_m, boxes, labels, pids, T, pack_seed)
                done += 1
        pack += 1
