"""One frame's input to the tracker, checked: the detections that take part and the image's scale."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.cmc import check_frame
from tracker.errors import InputError

__all__ = ["FrameInput", "frame_input"]


@dataclass(frozen=True)
class FrameInput:
    """The detections of one frame that take part in association."""

    index: NDArray[np.intp]  # (K,) their indices in the input
    boxes: NDArray[np.float64]  # (K, 4) [x1, y1, x2, y2]
    scores: NDArray[np.float64]  # (K,)


def frame_input(
    boxes: NDArray[np.float64],
    scores: NDArray[np.float64],
    frame: NDArray[np.uint8] | None,
    image_size: tuple[int, int] | None,
    size: tuple[int, int] | None,
    min_score: float,
) -> tuple[FrameInput, float, tuple[int, int] | None]:
    """Validate one frame's input and keep the usable detections.

    Args:
        boxes: (N, 4) detections [x1, y1, x2, y2].
        scores: (N,) their scores.
        frame: The image, or None.
        image_size: (width, height) the boxes refer to, or None.
        size: The image size known so far, or None.
        min_score: Detections below it take no part.

    Returns:
        The detections with a high enough score and a non-empty box; the scale from the frame's pixels
        to the pixels the boxes refer to (1.0 unless both are known); the image size now known.

    Raises:
        InputError: Boxes and scores of the wrong shapes, not finite, a non-positive image size or a
            frame that is not an image.
    """
    det_boxes = np.asarray(boxes, dtype=np.float64)
    det_scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if det_boxes.size == 0:
        det_boxes = det_boxes.reshape(0, 4)
    if det_boxes.ndim != 2 or det_boxes.shape[1] != 4 or det_boxes.shape[0] != det_scores.shape[0]:
        raise InputError(
            f"boxes must be (N, 4) with N scores, got boxes {det_boxes.shape} and scores {det_scores.shape}"
        )
    if not (np.all(np.isfinite(det_boxes)) and np.all(np.isfinite(det_scores))):
        raise InputError("boxes and scores must be finite numbers")
    scale = 1.0
    if image_size is not None:
        if image_size[0] <= 0 or image_size[1] <= 0:
            raise InputError(f"image_size must be positive, got {image_size}")
        size = (int(image_size[0]), int(image_size[1]))
    if frame is not None:
        check_frame(frame)
        if image_size is None:
            size = (int(frame.shape[1]), int(frame.shape[0]))
        elif size is not None:
            scale = frame.shape[1] / size[0]
    valid = (det_scores >= min_score) & np.all(det_boxes[:, 2:] > det_boxes[:, :2], axis=1)
    det_idx = valid.nonzero()[0]
    return FrameInput(det_idx, det_boxes[det_idx], det_scores[det_idx]), scale, size
