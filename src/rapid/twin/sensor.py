"""The depth sensor model: what a D435-class active stereo camera does to the ideal depth.

Three effects, each switchable and seeded (frame `k` of seed `s` is always the same draw):

- **noise** growing with the square of the distance, the stereo error law
  `sigma_z = subpixel_px * z^2 / (fx_px * baseline_m)` (D435: 50 mm baseline, ~0.08 px subpixel
  RMS, so about 0.65 mm at 0.5 m and 2.6 mm at 1 m), then quantised to the depth unit (1 mm);
- **dropouts** on the dark glossy top cover: spatially correlated blobs (a smooth random field,
  thresholded) where the sheet returns no usable IR texture, read as 0 like a real invalid pixel;
- **ghosts**: the IR projector's multipath on the reflective sheet around metal fasteners. A ghost
  takes a blob over a fastener and the cover next to it and reports it several centimetres too
  deep; lifted to 3D it lands deeper and further out along the camera ray, and the fastener's box
  holds two depth clusters (the duplicate detections of the research scan).

Pixels outside `[depth_min_m, depth_max_m]` read 0 when `clip_range` is on. Units: m, px.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rapid.cell.spec import CameraIntrinsics
from rapid.errors import ValidationError

__all__ = ["SensorConfig", "SensorModel", "SensorOutput", "depth_sigma_m"]


class SensorConfig(BaseModel):
    """Switches and parameters of the depth model (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    noise: bool = True
    dropouts: bool = True
    ghosts: bool = True
    clip_range: bool = True
    baseline_m: float = Field(0.050, gt=0)
    subpixel_px: float = Field(0.08, ge=0)
    depth_unit_m: float = Field(0.001, ge=0, description="quantisation step (0: none)")
    dropout_fraction: float = Field(0.2, ge=0, le=1, description="share of cover pixels lost")
    dropout_blob_px: float = Field(10.0, gt=0, description="correlation length of the blobs")
    ghost_probability: float = Field(0.25, ge=0, le=1, description="per visible fastener")
    ghost_depth_m: tuple[float, float] = (0.02, 0.06)
    ghost_radius_factor: float = Field(1.6, ge=1.0, description="blob radius / fastener radius")
    ghost_labels: tuple[str, ...] = ("nut", "screw", "bolt", "interior screw")

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Every effect off: the rendered depth as it is (still clipped to the range)."""
        return cls(noise=False, dropouts=False, ghosts=False)


def depth_sigma_m(config: SensorConfig, fx_px: float, z_m: np.ndarray | float) -> np.ndarray:
    """Standard deviation of the depth noise at depth(s) `z_m` for a focal length `fx_px` [m]."""
    z = np.asarray(z_m, dtype=float)
    return config.subpixel_px * z**2 / (fx_px * config.baseline_m)


@dataclass(frozen=True)
class SensorOutput:
    """depth_m (H, W) float32 with 0 for no return; masks of what each effect did (for tests and
    datasets): dropout, ghost (True where a ghost replaced the depth), out_of_range."""

    depth_m: np.ndarray
    dropout: np.ndarray
    ghost: np.ndarray
    out_of_range: np.ndarray
    ghost_parts: tuple[str, ...] = ()


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], blob_px: float) -> np.ndarray:
    """A zero-mean, unit-variance random field with correlation length ~blob_px."""
    from scipy.ndimage import gaussian_filter

    h, w = shape
    step = max(1, int(blob_px / 2))
    coarse = rng.standard_normal((h // step + 2, w // step + 2))
    coarse = gaussian_filter(coarse, sigma=1.0, mode="wrap")
    field = np.kron(coarse, np.ones((step, step)))[:h, :w]
    field = gaussian_filter(field, sigma=step / 2.0)
    std = field.std()
    return (field - field.mean()) / (std if std > 0 else 1.0)


class SensorModel:
    """Applies `SensorConfig` to ideal depth. `seed` and the frame index fix every draw.

    Args:
        config: the switches and parameters.
        intrinsics: the depth image's intrinsics (range limits, focal length).
        seed: the model's seed.
    """

    def __init__(self, config: SensorConfig, intrinsics: CameraIntrinsics, seed: int = 0) -> None:
        self.config = config
        self.intrinsics = intrinsics
        self.seed = int(seed)

    def rng(self, frame_index: int, stream: str) -> np.random.Generator:
        return np.random.default_rng(
            [self.seed & 0xFFFFFFFF, int(frame_index) & 0xFFFFFFFF, zlib.crc32(stream.encode())]
        )

    def apply(
        self,
        depth_m: np.ndarray,
        *,
        frame_index: int = 0,
        segmentation: np.ndarray | None = None,
        owners: list[str] | None = None,
        part_labels: dict[str, str] | None = None,
        part_radius_px: dict[str, float] | None = None,
    ) -> SensorOutput:
        """The sensor's depth for ideal `depth_m` (H, W) [m].

        Dropouts and ghosts need to know where the cover and the fasteners are: `segmentation`
        (H, W) indices into `owners` (`rapid.twin.render.RenderedView`), `part_labels` (part id ->
        detector class) and `part_radius_px` (part id -> its radius in pixels, for the ghost blob).
        Without them those effects do nothing.
        """
        c = self.config
        ideal = np.asarray(depth_m, dtype=np.float32)
        if ideal.ndim != 2:
            raise ValidationError(f"needs shape (H, W), got {ideal.shape}", path="depth_m")
        h, w = ideal.shape
        out = ideal.astype(np.float64, copy=True)
        ghost = np.zeros((h, w), dtype=bool)
        dropout = np.zeros((h, w), dtype=bool)
        ghost_parts: list[str] = []
        have_seg = segmentation is not None and owners is not None
        if have_seg and segmentation.shape != (h, w):
            raise ValidationError(
                f"needs shape {(h, w)}, got {segmentation.shape}", path="segmentation"
            )

        if c.ghosts and have_seg and c.ghost_probability > 0:
            rng = self.rng(frame_index, "ghosts")
            cover = owners.index("cover") if "cover" in owners else -1
            labels = part_labels or {}
            radii = part_radius_px or {}
            vv, uu = np.mgrid[0:h, 0:w]
            counts = np.bincount(segmentation.ravel() + 1, minlength=len(owners) + 1)[1:]
            for i, owner in enumerate(owners):
                if not owner.startswith("part:"):
                    continue
                pid = owner[5:]
                draw = rng.uniform()  # one draw per part, visible or not: stable streams
                offset = rng.uniform(*c.ghost_depth_m)
                keep = rng.uniform(0.5, 1.0)
                if labels.get(pid) not in c.ghost_labels or draw >= c.ghost_probability:
                    continue
                if counts[i] == 0:
                    continue
                mask = segmentation == i
                v0, u0 = np.argwhere(mask).mean(axis=0)
                r = c.ghost_radius_factor * radii.get(pid, np.sqrt(mask.sum() / np.pi))
                near = (vv - v0) ** 2 + (uu - u0) ** 2 <= r * r
                region = near & (mask | (segmentation == cover))
                if not region.any():
                    continue
                speckle = rng.uniform(size=(h, w)) < keep
                hit = region & speckle
                out[hit] = ideal[hit] + offset
                ghost |= hit
                ghost_parts.append(pid)

        if c.noise:
            rng = self.rng(frame_index, "noise")
            sigma = depth_sigma_m(c, self.intrinsics.fx, out)
            out = out + rng.standard_normal((h, w)) * sigma
            if c.depth_unit_m > 0:
                out = np.round(out / c.depth_unit_m) * c.depth_unit_m

        if c.dropouts and have_seg and c.dropout_fraction > 0 and "cover" in owners:
            rng = self.rng(frame_index, "dropouts")
            cover_mask = segmentation == owners.index("cover")
            if cover_mask.any():
                field = _smooth_field(rng, (h, w), c.dropout_blob_px)
                threshold = np.quantile(field[cover_mask], 1.0 - c.dropout_fraction)
                dropout = cover_mask & (field > threshold)
                out[dropout] = 0.0

        out_of_range = np.zeros((h, w), dtype=bool)
        if c.clip_range:
            out_of_range = (out < self.intrinsics.depth_min_m) | (out > self.intrinsics.depth_max_m)
            out_of_range &= out != 0
            out[out_of_range] = 0.0
        return SensorOutput(
            depth_m=out.astype(np.float32),
            dropout=dropout,
            ghost=ghost,
            out_of_range=out_of_range,
            ghost_parts=tuple(ghost_parts),
        )
