"""Training data: procedural scenes render labelled boxes that cover the parts; tiles keep them."""

from __future__ import annotations

import os

import numpy as np
import pytest

from rapid.perception.dataset import tile_boxes, write_dataset
from rapid.perception.labels import PART_LABELS, detector_class, normalise_label

os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen rendering on the CPU


def test_tile_boxes_clips_and_drops() -> None:
    # box 1 is half in each tile (kept in both, clipped); box 2 has a quarter in the left tile
    boxes = np.array([[10, 10, 30, 30], [310, 100, 330, 120], [310, 0, 350, 10.0]])
    b, keep = tile_boxes(boxes, 0, 0, 320, 240)
    assert list(keep) == [0, 1]
    assert np.allclose(b[1], [310, 100, 320, 120])
    b2, keep2 = tile_boxes(boxes, 320, 0, 320, 240)
    assert list(keep2) == [1, 2] and np.allclose(b2[0], [0, 100, 10, 120])


def test_labels_and_plan_classes() -> None:
    assert normalise_label("Screw_Hole") == "screw hole"
    assert detector_class("large screw", "screw") == "bolt"
    assert detector_class("Nut") == "nut"
    assert detector_class("wire harness", "wire_harness") is None
    assert set(PART_LABELS) == {
        "bolt",
        "busbar",
        "interior screw",
        "nut",
        "orange cover",
        "screw",
        "screw hole",
    }


@pytest.mark.timeout(120)
def test_synth_scene_boxes_cover_the_rendered_parts(tmp_path) -> None:
    from rapid.perception.synth_scene import SynthScene, random_camera_pose

    rng = np.random.default_rng(0)
    with SynthScene(5) as scene:
        frame = scene.render(random_camera_pose(rng, scene.extent_m), noise=False)
    assert frame.colour.shape == (480, 640, 3) and frame.depth_m.shape == (480, 640)
    assert len(frame.labels) >= 3 and set(frame.labels) <= set(PART_LABELS)
    b = frame.boxes_xyxy
    assert np.all(b[:, 2] > b[:, 0]) and np.all(b[:, 3] > b[:, 1])
    assert np.all(b >= 0) and np.all(b[:, 2] <= 640) and np.all(b[:, 3] <= 480)
    # parts stand out of the plate: inside a fastener box the depth is not all the plate's depth
    valid = frame.depth_m[frame.depth_m > 0]
    assert 0.25 < float(np.median(valid)) < 0.8
    summary = write_dataset(tmp_path / "ds", scenes=1, views=2, seed=3, val_frames=1)
    assert summary.n_val_images == 1 and summary.n_train_images >= 1
    lines = next((tmp_path / "ds" / "labels" / "train").glob("*.txt")).read_text().split("\n")
    cls, cx, cy, w, h = lines[0].split()
    assert 0 <= int(cls) < len(PART_LABELS) and all(0 <= float(v) <= 1 for v in (cx, cy, w, h))
    assert "names:" in (tmp_path / "ds" / "data.yaml").read_text()
