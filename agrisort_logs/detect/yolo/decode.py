"""From one frame's raw YOLO output to its detections: threshold, class filter, NMS, back to frame pixels.

As the exporters' own predict code does it: each anchor takes its best class (a YOLOv5 anchor first needs
objectness above the threshold, and its scores are objectness times class score), keeps it where that
score is above ``conf`` and the class is wanted, at most 30000 candidates (the best) go to NMS
(class-aware unless asked otherwise; OpenCV's ``cv2.dnn.NMSBoxes``), and at most 300 boxes stay. Boxes
are mapped from input pixels to the frame's pixels and clipped to the frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.detect.base import Detections
from agrisort_logs.detect.yolo.layout import Layout
from agrisort_logs.detect.yolo.letterbox import Letterbox

__all__ = ["MAX_DETECTIONS", "MAX_NMS", "Decoder"]

MAX_NMS = 30000
"""The most candidates that go into NMS (the best by score), as in ultralytics."""

MAX_DETECTIONS = 300
"""The most detections a frame keeps, as in ultralytics (``max_det``)."""


@dataclass(frozen=True)
class Decoder:
    """Decodes a model's output, one frame at a time.

    Attributes:
        layout: The model's output layout.
        names: The class names, by index (``layout.classes`` of them).
        conf: Scores must be above this.
        iou: NMS drops a box whose IoU with a better one is above this.
        classes: The class indices to keep; None keeps all.
        class_agnostic: NMS across classes rather than within each.
    """

    layout: Layout
    names: Sequence[str]
    conf: float
    iou: float
    classes: frozenset[int] | None = None
    class_agnostic: bool = False

    def __call__(self, output: NDArray[np.float32], box: Letterbox) -> Detections:
        """The detections of one frame from its slice of the first output (batch dimension removed)."""
        rows = output if self.layout.channels_first else output.T  # (columns, anchors)
        head, nc = self.layout.head, self.layout.classes
        if self.layout.family == "yolov5":
            anchors = np.flatnonzero(rows[4] > self.conf)
            scores = rows[head : head + nc, anchors] * rows[4, anchors]
        else:
            scores = rows[head : head + nc]
            anchors = None
        if nc == 1:
            class_ids = np.zeros(scores.shape[1], dtype=np.intp)
            best = scores[0]
        else:
            class_ids = scores.argmax(axis=0)
            best = np.take_along_axis(scores, class_ids[None, :], axis=0)[0]
        keep = best > self.conf
        if self.classes is not None:
            keep &= np.isin(class_ids, np.fromiter(self.classes, dtype=np.intp))
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            return Detections.empty()
        if kept.size > MAX_NMS:
            kept = kept[np.argsort(-best[kept], kind="stable")[:MAX_NMS]]
        columns = kept if anchors is None else anchors[kept]
        xywh = rows[0:4, columns].T.astype(np.float64)
        score, cls = best[kept].astype(np.float32), class_ids[kept]
        tl = np.column_stack([xywh[:, 0] - xywh[:, 2] / 2, xywh[:, 1] - xywh[:, 3] / 2, xywh[:, 2:4]])
        picked = self._nms(tl, score, cls)[:MAX_DETECTIONS]
        c, half = xywh[picked, 0:2], xywh[picked, 2:4] / 2
        xyxy = np.column_stack([c - half, c + half])
        return Detections(
            box.to_frame(xyxy),
            score[picked].astype(np.float64),
            [self.names[int(c)] for c in cls[picked]],
        )

    def _nms(
        self, tl: NDArray[np.float64], score: NDArray[np.float32], cls: NDArray[np.intp]
    ) -> NDArray[np.intp]:
        """The indices NMS keeps, best first (boxes as top-left x, y, width, height)."""
        boxes: Any = tl  # OpenCV's stubs want sequences; it takes arrays
        scores: Any = score
        if self.class_agnostic or self.layout.classes == 1:
            picked = cv2.dnn.NMSBoxes(boxes, scores, 0.0, self.iou)
        else:
            ids: Any = cls.astype(np.int32)
            picked = cv2.dnn.NMSBoxesBatched(boxes, scores, ids, 0.0, self.iou)
        return np.asarray(picked, dtype=np.intp).reshape(-1)
