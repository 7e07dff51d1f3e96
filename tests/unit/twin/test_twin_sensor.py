"""The depth sensor model: switchable, seeded, noise growing with z^2, dropouts and ghosts where
the physics puts them. Synthetic depth and segmentation (no rendering needed)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError as PydanticValidationError

from rapid.cell.spec import CameraIntrinsics
from rapid.errors import ValidationError
from rapid.twin.sensor import SensorConfig, SensorModel, depth_sigma_m

INTR = CameraIntrinsics(width=160, height=120, fx=154.0, fy=154.0, cx=79.5, cy=59.5)
OWNERS = ["", "robot", "pack", "cover", "part:n1", "part:s1", "part:b1"]
LABELS = {"n1": "nut", "s1": "screw", "b1": "busbar"}


def _scene(z: float = 0.5):
    """A cover at depth z with a nut, a screw and a busbar standing 8 mm proud of it."""
    depth = np.full((120, 160), z, dtype=np.float32)
    seg = np.full((120, 160), 3, dtype=np.int32)
    seg[:, :10] = 2  # a strip of tray
    vv, uu = np.mgrid[0:120, 0:160]
    for idx, (u0, v0) in ((4, (40, 40)), (5, (110, 40)), (6, (80, 90))):
        disc = (uu - u0) ** 2 + (vv - v0) ** 2 <= 36
        seg[disc] = idx
        depth[disc] = z - 0.008
    return depth, seg


def _apply(config: SensorConfig, depth, seg, seed=0, frame=0):
    model = SensorModel(config, INTR, seed=seed)
    radii = {"n1": 6.0, "s1": 6.0, "b1": 6.0}
    return model.apply(
        depth,
        frame_index=frame,
        segmentation=seg,
        owners=OWNERS,
        part_labels=LABELS,
        part_radius_px=radii,
    )


def test_ideal_config_changes_nothing_in_range():
    depth, seg = _scene()
    out = _apply(SensorConfig.ideal(), depth, seg)
    np.testing.assert_array_equal(out.depth_m, depth)
    assert not out.dropout.any() and not out.ghost.any() and out.depth_m.dtype == np.float32


def test_out_of_range_reads_zero_and_clip_can_be_switched_off():
    depth = np.full((120, 160), 0.2, dtype=np.float32)  # closer than depth_min (0.28 m)
    depth[:, 80:] = 4.0  # beyond depth_max (3 m)
    assert not _apply(SensorConfig.ideal(), depth, None).depth_m.any()
    raw = _apply(SensorConfig.ideal().model_copy(update={"clip_range": False}), depth, None)
    np.testing.assert_array_equal(raw.depth_m, depth)


@pytest.mark.parametrize("z", [0.4, 0.8, 1.6])
def test_noise_sigma_follows_the_stereo_law(z):
    cfg = SensorConfig(dropouts=False, ghosts=False, depth_unit_m=0.0)
    depth = np.full((120, 160), z, dtype=np.float32)
    out = _apply(cfg, depth, None)
    measured = float(np.std(out.depth_m - z))
    expected = float(depth_sigma_m(cfg, INTR.fx, z))
    assert abs(measured / expected - 1.0) < 0.05  # 19 200 samples: ~0.5 % standard error
    assert abs(float(np.mean(out.depth_m - z))) < 4 * expected / np.sqrt(depth.size)


def test_noise_grows_with_the_square_of_depth():
    cfg = SensorConfig(dropouts=False, ghosts=False, depth_unit_m=0.0)
    stds = {}
    for z in (0.5, 1.0, 2.0):
        out = _apply(cfg, np.full((120, 160), z, dtype=np.float32), None)
        stds[z] = float(np.std(out.depth_m - z))
    assert stds[1.0] / stds[0.5] == pytest.approx(4.0, rel=0.08)
    assert stds[2.0] / stds[1.0] == pytest.approx(4.0, rel=0.08)


def test_noise_is_quantised_to_the_depth_unit():
    out = _apply(SensorConfig(dropouts=False, ghosts=False), *_scene(0.7))
    mm = out.depth_m.astype(np.float64) * 1000.0
    assert np.allclose(mm, np.round(mm), atol=1e-3)


def test_seeded_reproducible_and_frames_differ():
    depth, seg = _scene()
    cfg = SensorConfig(ghost_probability=1.0)
    a = _apply(cfg, depth, seg, seed=4, frame=7)
    b = _apply(cfg, depth, seg, seed=4, frame=7)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    assert not np.array_equal(a.depth_m, _apply(cfg, depth, seg, seed=4, frame=8).depth_m)
    assert not np.array_equal(a.depth_m, _apply(cfg, depth, seg, seed=5, frame=7).depth_m)


def test_dropouts_only_on_the_cover_in_blobs_at_the_set_fraction():
    depth, seg = _scene()
    cfg = SensorConfig(noise=False, ghosts=False, dropout_fraction=0.3)
    out = _apply(cfg, depth, seg)
    cover = seg == 3
    assert np.all(out.depth_m[out.dropout] == 0)
    assert not (out.dropout & ~cover).any()  # never on parts or the tray
    assert out.dropout[cover].mean() == pytest.approx(0.3, abs=0.02)
    # blobs, not salt and pepper: most dropped pixels have a dropped right-hand neighbour
    d = out.dropout
    assert (d[:, :-1] & d[:, 1:]).sum() / d[:, :-1].sum() > 0.8
    off = _apply(cfg.model_copy(update={"dropouts": False}), depth, seg)
    assert not off.dropout.any() and np.all(off.depth_m > 0)


def test_ghosts_put_fasteners_centimetres_too_deep_and_spare_other_parts():
    depth, seg = _scene()
    cfg = SensorConfig(noise=False, dropouts=False, ghost_probability=1.0)
    out = _apply(cfg, depth, seg)
    assert set(out.ghost_parts) == {"n1", "s1"}  # the busbar is no fastener
    lo, hi = cfg.ghost_depth_m
    delta = out.depth_m[out.ghost] - depth[out.ghost]
    assert delta.size > 0 and np.all((delta >= lo - 1e-6) & (delta <= hi + 1e-6))
    # the ghost covers part of the fastener and the glossy cover around it, nothing else
    assert np.isin(seg[out.ghost], [3, 4, 5]).all()
    nut = seg == 4
    assert 0.3 < (out.ghost & nut).sum() / nut.sum() <= 1.0
    # so the box of the nut holds two depth clusters: the duplicate return
    vals = out.depth_m[nut]
    assert vals.max() - vals.min() > lo - 1e-6
    assert not _apply(cfg.model_copy(update={"ghosts": False}), depth, seg).ghost.any()


def test_ghost_probability_is_per_fastener_and_seeded():
    depth, seg = _scene()
    cfg = SensorConfig(noise=False, dropouts=False, ghost_probability=0.5)
    hits = [len(_apply(cfg, depth, seg, seed=1, frame=k).ghost_parts) for k in range(200)]
    assert np.mean(hits) == pytest.approx(1.0, abs=0.15)  # 2 fasteners x 0.5


def test_bad_input_is_refused():
    model = SensorModel(SensorConfig(), INTR)
    with pytest.raises(ValidationError, match="depth_m"):
        model.apply(np.zeros((3, 4, 2)))
    with pytest.raises(ValidationError, match="segmentation"):
        model.apply(np.zeros((120, 160)), segmentation=np.zeros((10, 10), int), owners=OWNERS)
    with pytest.raises(PydanticValidationError):
        SensorConfig(dropout_fraction=1.5)
