"""`MetalHeadDetector`: a classical detector of bright metal fastener heads on the dark cover.

Used when no trained model is installed (`rapid.perception.load_detector` raises): it thresholds
the luminance against the local background (a box filter), labels the connected components and
keeps those of a fastener's size. Every fastener comes out as `"fastener"` (the removal skills
need where, not which); a trained model's labels are mapped to it the same way
(`rapid.perception.labels.FASTENER_LABELS`). Image pixels only: it knows nothing of the twin.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from rapid.perception.detector import Detection2D, Detector, check_image

__all__ = ["MetalHeadDetector", "FASTENER"]

FASTENER = "fastener"


class MetalHeadDetector(Detector):
    """Bright compact blobs of `min_px`..`max_px` pixels, `contrast` levels above the background."""

    vocabulary = (FASTENER,)

    def __init__(
        self,
        contrast: float = 40.0,
        min_px: int = 12,
        max_px: int = 6000,
        background_px: int = 61,
        score_threshold: float = 0.3,
    ) -> None:
        self.contrast = float(contrast)
        self.min_px = int(min_px)
        self.max_px = int(max_px)
        self.background_px = int(background_px)
        self.score_threshold = float(score_threshold)

    def detect(
        self,
        colour: np.ndarray,
        prompts: Sequence[str] | None = None,
        score_threshold: float | None = None,
    ) -> list[Detection2D]:
        img = check_image(colour).astype(np.float32)
        lum = img @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        k = min(self.background_px, 2 * (min(lum.shape) // 2) - 1)
        # background: a low percentile over a window wider than a head, so a head filling
        # most of a small region-of-interest frame does not raise its own background
        bg = ndimage.percentile_filter(lum[::4, ::4], 20, size=max(3, k // 4))
        bg = ndimage.zoom(bg, (lum.shape[0] / bg.shape[0], lum.shape[1] / bg.shape[1]), order=1)
        mask = (lum - bg[: lum.shape[0], : lum.shape[1]]) > self.contrast
        mask = ndimage.binary_closing(mask, iterations=1)
        mask = ndimage.binary_fill_holes(mask)
        labels, n = ndimage.label(mask)
        out: list[Detection2D] = []
        thr = self.score_threshold if score_threshold is None else score_threshold
        h, w = lum.shape
        for i, sl in enumerate(ndimage.find_objects(labels), start=1):
            if sl is None:
                continue
            region = labels[sl] == i
            area = int(region.sum())
            if not self.min_px <= area <= self.max_px:
                continue
            ys, xs = sl
            bw, bh = xs.stop - xs.start, ys.stop - ys.start
            aspect = min(bw, bh) / max(bw, bh)
            fill = area / float(bw * bh)
            if aspect < 0.6 or fill < 0.5:
                continue  # bars, edges, reflections: not a round / hex head
            touches = xs.start == 0 or ys.start == 0 or xs.stop == w or ys.stop == h
            score = float(min(1.0, 0.5 * aspect + 0.5 * fill)) * (0.6 if touches else 1.0)
            if score < thr:
                continue
            box = np.array([xs.start, ys.start, xs.stop, ys.stop], dtype=float)
            out.append(Detection2D(FASTENER, box, score))
        out.sort(key=lambda d: -d.score)
        return out
