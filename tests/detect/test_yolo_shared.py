"""The YOLO detector on the real model in ../shared/models (a YOLOv8n-seg apple detector): the boxes its
README lists, from the TorchScript and the ONNX export alike."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import SHARED

from agrisort_logs.detect.yolo import YoloDetector, load_detector

MODELS = SHARED / "models"
pytestmark = [
    pytest.mark.skipif(not MODELS.is_dir(), reason=f"{MODELS} is absent (the shared model files)"),
    pytest.mark.slow,  # the shared YOLOv8 model on full-size frames
]

# models/README.md: fruits.jpg (512x480) at conf 0.25, IoU 0.45
FRUITS = [
    ([277.7, 76.3, 301.4, 92.0], 0.604),
    ([139.3, 65.6, 169.9, 89.2], 0.515),
    ([173.9, 50.2, 193.9, 72.4], 0.497),
    ([258.1, 253.1, 275.4, 270.2], 0.447),
]
APPLES_32PX_INCLUDE = [[92.6, 95.5, 120.4, 121.8], [306.5, 307.8, 333.6, 335.0]]


@pytest.fixture(scope="module", params=["yolov8n-seg-apple.torchscript", "yolov8n-seg-apple.onnx"])
def detector(request: pytest.FixtureRequest) -> YoloDetector:
    pytest.importorskip("torch" if str(request.param).endswith(".torchscript") else "onnxruntime")
    return load_detector(MODELS / str(request.param))


def image(name: str) -> np.ndarray:
    out = cv2.imread(str(MODELS / "images" / name))
    assert out is not None
    return out


def test_what_the_model_is(detector: YoloDetector) -> None:
    assert str(detector.layout) == "yolov8-segment, 1 class, from metadata"
    assert detector.names == ["object"]
    assert detector.imgsz == (640, 640) and detector.imgsz_fixed
    if detector.backend.format == "onnx":  # its input is (1, 3, 640, 640)
        assert detector.fixed_batch == 1
        assert "fixed batch 1 (frames run one at a time)" in detector.describe()
    else:  # the trace reads its batch from the input: a batch of 2 runs as two of 1
        assert detector.fixed_batch is None and detector.batch_checked


def test_the_readme_boxes(detector: YoloDetector) -> None:
    fruits, apples, apple, orange = detector.detect(
        [image("fruits.jpg"), image("apples_9x32px.png"), image("apple.jpg"), image("orange.jpg")]
    )
    np.testing.assert_allclose(fruits.boxes, [b for b, _ in FRUITS], atol=0.1)
    np.testing.assert_allclose(fruits.scores, [s for _, s in FRUITS], atol=0.001)
    assert fruits.class_ids == ["object"] * 4
    assert len(apples.scores) == 9
    assert apples.scores.min() >= 0.870 - 0.001 and apples.scores.max() <= 0.911 + 0.001
    for box in APPLES_32PX_INCLUDE:
        assert np.abs(apples.boxes - box).max(axis=1).min() < 0.1
    assert len(apple.scores) == 0 and len(orange.scores) == 0


def test_full_resolution_frames(detector: YoloDetector) -> None:
    apples = image("apples_9x32px.png")
    [alone] = detector.detect([apples])
    # twice the size (nearest): the letterbox halves it back to the very same input, so boxes double
    [double] = detector.detect([cv2.resize(apples, (1280, 1280), interpolation=cv2.INTER_NEAREST)])
    np.testing.assert_allclose(double.boxes, alone.boxes * 2, atol=1e-3)
    np.testing.assert_allclose(double.scores, alone.scores, atol=1e-6)
    # rows 140-500 (the middle row of apples) at twice the size, 1280x720: padded 140 rows on top again
    band = cv2.resize(apples[140:500], (1280, 720), interpolation=cv2.INTER_NEAREST)
    [wide] = detector.detect([band])
    middle = alone.boxes[np.abs((alone.boxes[:, 1] + alone.boxes[:, 3]) / 2 - 320) < 50]
    assert len(middle) == 3 and len(wide.scores) == 3
    expected = (middle - [0, 140, 0, 140]) * 2
    order = np.argsort(expected[:, 0])
    np.testing.assert_allclose(wide.boxes[np.argsort(wide.boxes[:, 0])], expected[order], atol=0.5)


def test_grey_frames_are_their_bgr_copies(detector: YoloDetector) -> None:
    grey = cv2.cvtColor(image("apples_9x32px.png"), cv2.COLOR_BGR2GRAY)
    as_grey, as_bgr = detector.detect([grey, cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)])
    np.testing.assert_array_equal(as_grey.boxes, as_bgr.boxes)
    np.testing.assert_array_equal(as_grey.scores, as_bgr.scores)
