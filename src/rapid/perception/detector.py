"""The detector interface: a colour image and text prompts in, labelled 2D boxes out.

    det = load_detector()                          # the shipped ONNX model, CPU only
    for d in det.detect(colour, ["screw", "nut"]):
        d.label, d.box_xyxy, d.score               # text, pixels (x right, y down), [0, 1]

Back-ends: `OnnxDetector` (`rapid.perception.onnx_detector`, the default) and `UltralyticsDetector`
(`rapid.perception.ultralytics_detector`, optional extra, local weights only).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rapid.errors import ValidationError
from rapid.perception.labels import normalise_label

__all__ = ["Detection2D", "Detector", "load_detector", "check_image"]


@dataclass(frozen=True)
class Detection2D:
    """One 2D detection: text label, box `x1, y1, x2, y2` in image pixels, confidence in [0, 1]."""

    label: str
    box_xyxy: np.ndarray
    score: float


def check_image(colour: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3) uint8 RGB image."""
    arr = np.asarray(colour)
    if (
        arr.ndim != 3
        or arr.shape[2] != 3
        or arr.dtype != np.uint8
        or arr.shape[0] < 8
        or arr.shape[1] < 8
    ):
        raise ValidationError(
            f"needs an (H, W, 3) uint8 RGB image, got shape {arr.shape} dtype {arr.dtype}",
            path="colour",
        )
    return arr


class Detector(ABC):
    """Detect parts named by text prompts in an RGB image."""

    #: the vocabulary the back-end can detect (None: open vocabulary, any text prompt)
    vocabulary: tuple[str, ...] | None = None

    def resolve_prompts(self, prompts: Sequence[str] | None) -> tuple[str, ...]:
        """Normalised prompts; `None` means the whole vocabulary. Unknown prompts are refused."""
        if prompts is None:
            if self.vocabulary is None:
                raise ValidationError("an open-vocabulary detector needs prompts", path="prompts")
            return self.vocabulary
        if isinstance(prompts, str):
            prompts = [prompts]
        out: list[str] = []
        for i, p in enumerate(prompts):
            if not isinstance(p, str) or not p.strip():
                raise ValidationError(f"needs non-empty text, got {p!r}", path=f"prompts[{i}]")
            q = normalise_label(p)
            if self.vocabulary is not None and q not in self.vocabulary:
                raise ValidationError(
                    f"{p!r} is not in this model's vocabulary {list(self.vocabulary)}; "
                    "use the ultralytics back-end with YOLO-World weights for open vocabulary",
                    path=f"prompts[{i}]",
                )
            if q not in out:
                out.append(q)
        if not out:
            raise ValidationError("needs at least one prompt", path="prompts")
        return tuple(out)

    @abstractmethod
    def detect(
        self,
        colour: np.ndarray,
        prompts: Sequence[str] | None = None,
        score_threshold: float | None = None,
    ) -> list[Detection2D]:
        """Detections of the prompted labels in `colour` ((H, W, 3) uint8 RGB), best first."""


def load_detector(backend: str = "onnx", model: str | None = None, **kwargs) -> Detector:
    """Build a detector: `"onnx"` (default; `model` None = the shipped model) or `"ultralytics"`."""
    if backend == "onnx":
        from rapid.perception.onnx_detector import OnnxDetector

        return OnnxDetector(model, **kwargs)
    if backend == "ultralytics":
        from rapid.perception.ultralytics_detector import UltralyticsDetector

        if model is None:
            raise ValidationError(
                "the ultralytics back-end needs a local weights file", path="model"
            )
        return UltralyticsDetector(model, **kwargs)
    raise ValidationError(
        f"unknown back-end {backend!r}; use 'onnx' or 'ultralytics'", path="backend"
    )
