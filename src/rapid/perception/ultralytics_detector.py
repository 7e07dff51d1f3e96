"""Optional back-end: ultralytics YOLO-World / YOLO11 weights the user already has (local files only).

`pip install rapid-disassembly[vision-train]` brings ultralytics; it is imported lazily, in offline
mode, so nothing is ever downloaded. With YOLO-World weights the prompts are set as the model's
classes (true open vocabulary, needs the CLIP text encoder available locally); with a closed-set
YOLO model the prompts must be among its class names.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rapid.errors import ConfigError, ValidationError
from rapid.perception.detector import Detection2D, Detector, check_image
from rapid.perception.labels import normalise_label

__all__ = ["UltralyticsDetector"]


class UltralyticsDetector(Detector):
    """Detector over `ultralytics.YOLO` / `YOLOWorld` from a local weights file.

    Args:
        weights: path to a local `.pt` (or any format ultralytics loads); URLs are refused.
        score_threshold: minimum confidence kept; iou_threshold: NMS threshold (ultralytics' own).
        imgsz: inference size (default: the model's).
    """

    def __init__(
        self,
        weights: str | Path,
        score_threshold: float = 0.25,
        iou_threshold: float = 0.5,
        imgsz: int | tuple[int, int] | None = None,
    ) -> None:
        w = str(weights)
        if "://" in w:
            raise ValidationError("needs a local file; downloads are not allowed", path="weights")
        if not Path(w).is_file():
            raise ConfigError(f"weights file {w!r} not found")
        os.environ.setdefault("YOLO_OFFLINE", "1")
        os.environ.setdefault("YOLO_AUTOINSTALL", "false")
        try:
            from ultralytics import YOLO
        except ImportError as exc:  # pragma: no cover - depends on the optional extra
            raise ConfigError(
                "the ultralytics back-end needs the optional extra: pip install 'rapid-disassembly[vision-train]'"
            ) from exc
        self._model = YOLO(w)
        self.open_vocabulary = hasattr(self._model, "set_classes") and "world" in w.lower()
        names = getattr(self._model, "names", None) or {}
        self._names = {int(k): normalise_label(v) for k, v in dict(names).items()}
        self.vocabulary = (
            None if self.open_vocabulary else tuple(self._names[k] for k in sorted(self._names))
        )
        self._classes_set: tuple[str, ...] | None = None
        self.score_threshold = score_threshold
        self.iou_threshold = iou_threshold
        self.imgsz = imgsz

    def detect(
        self,
        colour: np.ndarray,
        prompts: Sequence[str] | None = None,
        score_threshold: float | None = None,
    ) -> list[Detection2D]:
        img = check_image(colour)
        labels = self.resolve_prompts(prompts)
        if self.open_vocabulary and self._classes_set != labels:
            self._model.set_classes(list(labels))
            self._classes_set = labels
            self._names = dict(enumerate(labels))
        wanted = [k for k, v in self._names.items() if v in labels]
        kwargs = {"classes": wanted} if not self.open_vocabulary else {}
        if self.imgsz is not None:
            kwargs["imgsz"] = self.imgsz
        res = self._model.predict(
            img[..., ::-1],  # ultralytics takes numpy images as BGR
            conf=self.score_threshold if score_threshold is None else score_threshold,
            iou=self.iou_threshold,
            verbose=False,
            device="cpu",
            **kwargs,
        )[0]
        boxes = res.boxes
        xyxy = boxes.xyxy.cpu().numpy()
        conf = boxes.conf.cpu().numpy()
        cls = boxes.cls.cpu().numpy().astype(int)
        order = np.argsort(-conf)
        return [
            Detection2D(self._names[int(cls[i])], xyxy[i].astype(np.float64), float(conf[i]))
            for i in order
        ]
