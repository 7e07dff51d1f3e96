"""Detector plumbing that needs no model: prompts, vocabulary metadata, letterbox, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from rapid.errors import ConfigError, ValidationError
from rapid.perception.detector import Detector, check_image, load_detector
from rapid.perception.onnx_detector import letterbox, read_vocabulary


class _Fixed(Detector):
    vocabulary = ("screw", "nut")

    def detect(self, colour, prompts=None, score_threshold=None):
        return []


def test_prompts_are_normalised_and_checked_against_the_vocabulary() -> None:
    d = _Fixed()
    assert d.resolve_prompts(None) == ("screw", "nut")
    assert d.resolve_prompts(["Nut", "nut ", "SCREW"]) == ("nut", "screw")
    assert d.resolve_prompts("screw") == ("screw",)
    for bad, path in (
        (["washer"], r"prompts\[0\]"),
        (["nut", ""], r"prompts\[1\]"),
        ([], "prompts"),
    ):
        with pytest.raises(ValidationError, match=path):
            d.resolve_prompts(bad)


def test_vocabulary_from_metadata() -> None:
    labels = ["bolt", "screw_hole"]
    assert read_vocabulary({"rapid.labels": '["bolt", "screw_hole"]'}, 2) == ("bolt", "screw hole")
    assert read_vocabulary({"names": "{0: 'bolt', 1: 'Screw Hole'}"}, 2) == ("bolt", "screw hole")
    with pytest.raises(ConfigError, match="classes"):
        read_vocabulary({"rapid.labels": '["bolt"]'}, 2)
    with pytest.raises(ConfigError, match="metadata"):
        read_vocabulary({}, len(labels))


def test_letterbox_keeps_aspect_and_maps_back() -> None:
    img = np.zeros((240, 320, 3), np.uint8)
    img[100:140, 150:170] = 255
    out, s, (dx, dy) = letterbox(img, (480, 640))
    assert out.shape == (480, 640, 3) and s == pytest.approx(2.0) and (dx, dy) == (0.0, 0.0)
    ys, xs = np.nonzero(out[..., 0] > 128)
    assert (xs.min() - dx) / s == pytest.approx(150, abs=1) and (
        ys.max() + 1 - dy
    ) / s == pytest.approx(140, abs=1)
    tall, s2, (dx2, dy2) = letterbox(np.zeros((480, 480, 3), np.uint8), (480, 640))
    assert s2 == 1.0 and dx2 == 80.0 and tall[0, 0, 0] == 114


def test_bad_images_backends_and_weights_are_refused(tmp_path) -> None:
    with pytest.raises(ValidationError, match="colour"):
        check_image(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValidationError, match="colour"):
        check_image(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(ValidationError, match="backend"):
        load_detector("tensorrt")
    with pytest.raises(ValidationError, match="model"):
        load_detector("ultralytics")
    with pytest.raises(ValidationError, match="weights"):
        load_detector("ultralytics", "https://example.org/yolo.pt")
    with pytest.raises(ConfigError, match="not found"):
        load_detector("ultralytics", str(tmp_path / "missing.pt"))
    with pytest.raises(ConfigError, match="not found"):
        load_detector("onnx", str(tmp_path / "missing.onnx"))


def test_inference_threads_from_the_environment_are_checked(monkeypatch) -> None:
    from rapid.perception.onnx_detector import INFERENCE_THREADS_ENV, OnnxDetector

    monkeypatch.setenv(INFERENCE_THREADS_ENV, "two")
    with pytest.raises(ConfigError, match=INFERENCE_THREADS_ENV):
        OnnxDetector()
    monkeypatch.setenv(INFERENCE_THREADS_ENV, "1")
    det = OnnxDetector()
    assert det.detect(np.zeros((*det.input_hw, 3), np.uint8)) == []
