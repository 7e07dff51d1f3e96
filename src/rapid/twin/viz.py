"""Images for people: a colourised depth map and PNG writing.

`depth_to_rgb` maps depth [m] to the Turbo colour map (near = red, far = blue; Google's polynomial
approximation, no matplotlib needed); pixels without a return (0) are black.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["depth_to_rgb", "save_png"]

_TURBO_R = (0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943)
_TURBO_G = (0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604)
_TURBO_B = (0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973)


def _turbo(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    out = []
    for coeffs in (_TURBO_R, _TURBO_G, _TURBO_B):
        acc = np.zeros_like(x)
        for c in reversed(coeffs):
            acc = acc * x + c
        out.append(acc)
    return np.clip(np.stack(out, axis=-1), 0.0, 1.0)


def depth_to_rgb(
    depth_m: np.ndarray, near_m: float | None = None, far_m: float | None = None
) -> np.ndarray:
    """(H, W, 3) uint8 on the Turbo map, near red and far blue; no return (0 or non-finite)
    black. With `near_m` and `far_m` the map is linear in depth between them; without, it is
    histogram-equalised over the valid pixels (each colour covers as many pixels), which shows
    millimetre steps — a fastener on a flange — next to metres of floor."""
    d = np.asarray(depth_m, dtype=float)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return np.zeros((*d.shape, 3), dtype=np.uint8)
    if near_m is None or far_m is None:
        values = np.round(d[valid], 4)  # 0.1 mm bins
        uniq, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
        cdf = (np.cumsum(counts) - 0.5 * counts) / counts.sum()
        x = np.zeros_like(d)
        x[valid] = 1.0 - cdf[inverse]
        del uniq
    else:
        lo, hi = float(near_m), float(far_m)
        if hi <= lo:
            hi = lo + 1e-3
        x = 1.0 - (d - lo) / (hi - lo)  # near -> 1 (red)
    rgb = (_turbo(np.where(valid, x, 0.0)) * 255.0 + 0.5).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG; returns the path."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(path, format="PNG")
    return path
