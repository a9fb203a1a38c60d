"""The detector between decoding and tracking: batches of decoded frames run on a thread of their own.

``process --model`` decodes every frame in colour at full resolution, collects them in batches, and runs
the model on a worker thread while the main thread goes on reading and decoding; frames come out in the
order they went in, each with its detections, for tracking. At most two batches are held.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from agrisort_logs.detect import Detections, Frame, ModelOptions
from agrisort_logs.recording.images import DecodedFrame

if TYPE_CHECKING:
    from agrisort_logs.detect.yolo import YoloDetector
    from agrisort_logs.pipeline.camera import CameraRun

__all__ = ["ModelStage", "open_model"]

_Item = tuple["CameraRun", Frame, DecodedFrame]
Ready = Callable[["CameraRun", Frame, DecodedFrame], None]


class ModelStage:
    """Runs ``detector`` on batches of ``batch`` decoded frames and hands each frame on with its detections.

    Args:
        detector: The opened model.
        batch: Frames per model call.
        on_ready: Called on the caller's thread with each frame, in the order given, detections filled in.
        timings: ``detect`` (seconds the model ran) and ``detect_wait`` (seconds waited) are added here.
    """

    def __init__(
        self, detector: YoloDetector, batch: int, on_ready: Ready, timings: dict[str, float]
    ) -> None:
        self.detector = detector
        self.batch = max(1, batch)
        self._on_ready = on_ready
        self._timings = timings
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="detect")
        self._current: list[_Item] = []
        self._inflight: deque[tuple[list[_Item], Future[tuple[list[Detections], float]]]] = deque()
        self.frames = 0
        self.detections = 0

    def add(self, cam: CameraRun, frame: Frame, decoded: DecodedFrame) -> None:
        """Take one decoded frame; a full batch goes to the model."""
        self._current.append((cam, frame, decoded))
        if len(self._current) >= self.batch:
            self._submit()

    def _submit(self) -> None:
        items, self._current = self._current, []
        if not items:
            return
        images = [d.image for _, _, d in items]
        self._inflight.append((items, self._pool.submit(self._run, images)))
        while len(self._inflight) > 1:
            self._finish_one()

    def _run(self, images: list[np.ndarray]) -> tuple[list[Detections], float]:
        t0 = time.perf_counter()
        dets = self.detector.detect(images)
        return dets, time.perf_counter() - t0

    def _finish_one(self) -> None:
        items, fut = self._inflight.popleft()
        t0 = time.perf_counter()
        dets, spent = fut.result()
        self._timings["detect"] = self._timings.get("detect", 0.0) + spent
        self._timings["detect_wait"] = self._timings.get("detect_wait", 0.0) + time.perf_counter() - t0
        for (cam, frame, decoded), d in zip(items, dets, strict=True):
            frame.detections = d
            self.frames += 1
            self.detections += len(d.scores)
            self._on_ready(cam, frame, decoded)

    def drain(self) -> None:
        """Run what is left and hand every frame on."""
        self._submit()
        while self._inflight:
            self._finish_one()

    def close(self) -> None:
        """Stop the worker (frames not handed on are dropped)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def open_model(model: ModelOptions | None) -> YoloDetector | None:
    """Open ``process --model``'s detector (torch / onnxruntime are imported only then)."""
    if model is None:
        return None
    from agrisort_logs.detect.yolo import load_detector

    classes: list[int | str] = [int(c) if c.isdigit() else c for c in model.classes]
    return load_detector(
        model.path,
        device=model.device,
        imgsz=model.imgsz,
        conf=model.conf,
        iou=model.iou,
        classes=classes or None,
        trust_model=model.trust_model,
    )
