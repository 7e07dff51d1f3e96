"""The default detector: a YOLO-family ONNX model on ONNX Runtime (CPU), NMS in numpy.

The model file carries its vocabulary as text in its metadata: `rapid.labels` (a JSON list, written
by `rapid.perception.train`) or, failing that, ultralytics' `names` (a Python dict literal). Its
single output is the raw YOLO head, `(1, 4 + C, N)`: box centre / size in input pixels, then the C
class probabilities (already sigmoid-ed). Images of another size are letterboxed to the model input.
"""

from __future__ import annotations

import ast
import json
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from rapid.errors import ConfigError, ValidationError
from rapid.perception.detector import Detection2D, Detector, check_image
from rapid.perception.labels import normalise_label
from rapid.perception.nms import batched_nms, cxcywh_to_xyxy

__all__ = ["OnnxDetector", "default_model_path", "read_vocabulary", "letterbox"]

DEFAULT_MODEL = "rapid-parts-yolo11n.onnx"


def default_model_path() -> Path:
    """The model shipped in `rapid/perception/models/` (`RAPID_DETECTOR_MODEL` overrides it)."""
    env = os.environ.get("RAPID_DETECTOR_MODEL")
    if env:
        return Path(env)
    return Path(str(resources.files("rapid.perception") / "models" / DEFAULT_MODEL))


def read_vocabulary(meta: dict[str, str], n_classes: int) -> tuple[str, ...]:
    """Class names (text) from an ONNX model's custom metadata."""
    if "rapid.labels" in meta:
        labels = json.loads(meta["rapid.labels"])
    elif "names" in meta:
        names = ast.literal_eval(meta["names"])
        labels = [names[k] for k in sorted(names)] if isinstance(names, dict) else list(names)
    else:
        raise ConfigError(
            "the ONNX model has no class names in its metadata ('rapid.labels' or 'names')"
        )
    labels = tuple(normalise_label(x) for x in labels)
    if len(labels) != n_classes:
        raise ConfigError(f"the model has {n_classes} classes but its metadata names {len(labels)}")
    return labels


def letterbox(
    colour: np.ndarray, out_hw: tuple[int, int]
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize keeping aspect ratio and pad (grey 114) to `out_hw`; returns (image, scale, (dx, dy))."""
    h, w = colour.shape[:2]
    H, W = out_hw
    if (h, w) == (H, W):
        return colour, 1.0, (0.0, 0.0)
    from PIL import Image

    s = min(H / h, W / w)
    nh, nw = max(1, round(h * s)), max(1, round(w * s))
    resized = np.asarray(Image.fromarray(colour).resize((nw, nh), Image.BILINEAR))
    out = np.full((H, W, 3), 114, dtype=np.uint8)
    dy, dx = (H - nh) // 2, (W - nw) // 2
    out[dy : dy + nh, dx : dx + nw] = resized
    return out, s, (float(dx), float(dy))


class OnnxDetector(Detector):
    """YOLO ONNX detector on the CPU.

    Args:
        model: path to the `.onnx` file (None: the shipped model).
        score_threshold: minimum class probability kept (default 0.25).
        iou_threshold: NMS IoU threshold within a class (default 0.5).
        max_detections: cap on detections per image.
        threads: ONNX Runtime intra-op threads (None: `RAPID_INFERENCE_THREADS` if set, e.g. by
            a campaign's workers, else ONNX Runtime's default, one per physical core).
    """

    def __init__(
        self,
        model: str | Path | None = None,
        score_threshold: float = 0.25,
        iou_threshold: float = 0.5,
        max_detections: int = 300,
        threads: int | None = None,
    ) -> None:
        import onnxruntime as ort

        path = Path(model) if model is not None else default_model_path()
        if not path.is_file():
            raise ConfigError(
                f"detector model {str(path)!r} not found; pass a local .onnx file "
                "(train one with `rapid vision train`)"
            )
        if not 0.0 <= score_threshold <= 1.0:
            raise ValidationError(
                f"must be in [0, 1], got {score_threshold}", path="score_threshold"
            )
        if not 0.0 < iou_threshold <= 1.0:
            raise ValidationError(f"must be in (0, 1], got {iou_threshold}", path="iou_threshold")
        opts = ort.SessionOptions()
        threads = threads or _threads_from_env()
        if threads:
            opts.intra_op_num_threads = int(threads)
        # idle pool threads would busy-wait on the cores the renderer, the twin and other trials
        # need: inference took 0.89 s spinning vs 0.47 s not, with another process on each core
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.log_severity_level = 3
        self.path = path
        self._session = ort.InferenceSession(
            str(path), sess_options=opts, providers=["CPUExecutionProvider"]
        )
        inp = self._session.get_inputs()[0]
        self._input_name = inp.name
        shape = inp.shape
        if not (isinstance(shape[2], int) and isinstance(shape[3], int)):
            raise ConfigError(f"the model input needs a fixed H and W, got {shape}")
        self.input_hw: tuple[int, int] = (int(shape[2]), int(shape[3]))
        out_shape = self._session.get_outputs()[0].shape
        n_classes = int(out_shape[1]) - 4
        meta = self._session.get_modelmeta().custom_metadata_map
        self.vocabulary = read_vocabulary(meta, n_classes)
        self.metadata: dict[str, str] = dict(meta)
        self.score_threshold = score_threshold
        self.iou_threshold = iou_threshold
        self.max_detections = max_detections

    def raw(self, colour: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float]]:
        """Run the network: (boxes cxcywh in input px (N, 4), class probabilities (N, C), scale, pad)."""
        img, s, pad = letterbox(check_image(colour), self.input_hw)
        x = np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        out = self._session.run(None, {self._input_name: x})[0][0]  # (4 + C, N)
        return out[:4].T, out[4:].T, s, pad

    def detect(
        self,
        colour: np.ndarray,
        prompts: Sequence[str] | None = None,
        score_threshold: float | None = None,
    ) -> list[Detection2D]:
        labels = self.resolve_prompts(prompts)
        thr = self.score_threshold if score_threshold is None else float(score_threshold)
        cols = np.array([self.vocabulary.index(lab) for lab in labels])
        boxes, probs, s, (dx, dy) = self.raw(colour)
        probs = probs[:, cols]
        cls = probs.argmax(axis=1)
        score = probs[np.arange(len(cls)), cls]
        keep = score >= thr
        if not np.any(keep):
            return []
        xyxy = cxcywh_to_xyxy(boxes[keep])
        score, cls = score[keep], cls[keep]
        xyxy = (xyxy - np.array([dx, dy, dx, dy])) / s
        h, w = colour.shape[:2]
        xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, w)
        xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, h)
        idx = batched_nms(xyxy, score, cls, self.iou_threshold)[: self.max_detections]
        return [Detection2D(labels[int(cls[i])], xyxy[i].copy(), float(score[i])) for i in idx]


INFERENCE_THREADS_ENV = "RAPID_INFERENCE_THREADS"


def _threads_from_env() -> int | None:
    raw = os.environ.get(INFERENCE_THREADS_ENV, "").strip()
    if not raw:
        return None
    if not raw.isdigit() or int(raw) < 1:
        raise ConfigError(f"{INFERENCE_THREADS_ENV} must be a positive integer, got {raw!r}")
    return int(raw)
