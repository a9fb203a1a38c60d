"""The exporters' preprocessing: letterbox to the model's input size, BGR to RGB, CHW, 0-1 floats.

It is the ultralytics ``LetterBox`` (centred, scale-up allowed, no minimal-rectangle padding), which the
YOLOv5 ``letterbox`` matches for a fixed input size:

1. r = min(h_in / h, w_in / w); resize to (round(w r), round(h r)) with ``cv2.INTER_LINEAR``;
2. pad with gray 114, centred: left = round(dw - 0.1), top = round(dh - 0.1), where dw and dh are half
   of the leftover width and height;
3. BGR to RGB, HWC to CHW, divide by 255 (float32).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.detect.errors import DetectorInputError

__all__ = ["PAD_VALUE", "Letterbox", "as_bgr", "letterbox", "make_batch"]

PAD_VALUE = 114
"""The gray of the padding, in every channel."""


@dataclass(frozen=True)
class Letterbox:
    """How one frame was fitted into the model's input.

    Attributes:
        r: The scale from frame pixels to input pixels.
        left: Columns of padding on the left.
        top: Rows of padding on the top.
        width: The frame's width (pixels).
        height: The frame's height (pixels).
    """

    r: float
    left: int
    top: int
    width: int
    height: int

    @staticmethod
    def fit(height: int, width: int, size: tuple[int, int]) -> Letterbox:
        """The letterbox of a ``height`` x ``width`` frame into an input of ``size`` (rows, columns)."""
        r = min(size[0] / height, size[1] / width)
        new_w, new_h = round(width * r), round(height * r)
        dw, dh = (size[1] - new_w) / 2, (size[0] - new_h) / 2
        return Letterbox(r, round(dw - 0.1), round(dh - 0.1), width, height)

    @property
    def resized(self) -> tuple[int, int]:
        """The frame's size once scaled, as (width, height)."""
        return round(self.width * self.r), round(self.height * self.r)

    def to_frame(self, boxes: NDArray[np.float64]) -> NDArray[np.float64]:
        """Map (N, 4) xyxy boxes in input pixels back to the frame's pixels, clipped to the frame."""
        out = np.empty_like(boxes)
        out[:, 0::2] = np.clip((boxes[:, 0::2] - self.left) / self.r, 0.0, self.width)
        out[:, 1::2] = np.clip((boxes[:, 1::2] - self.top) / self.r, 0.0, self.height)
        return out


def as_bgr(frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The frame as a 3-channel BGR image: grey (H, W) or (H, W, 1) and BGRA frames are converted.

    Raises:
        DetectorInputError: The frame is not 8-bit, or not 1, 3 or 4 channels.
    """
    if frame.dtype != np.uint8:
        raise DetectorInputError(f"a frame must be 8-bit (uint8), not {frame.dtype}")
    if frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 1):
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 4:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR), dtype=np.uint8)
    raise DetectorInputError(f"a frame must be grey, BGR or BGRA, not of shape {frame.shape}")


def letterbox(frame: NDArray[np.uint8], size: tuple[int, int]) -> tuple[NDArray[np.uint8], Letterbox]:
    """Fit a BGR (or grey) frame into an input of ``size`` (rows, columns): the padded BGR image and how.

    Raises:
        DetectorInputError: The frame is not an 8-bit grey, BGR or BGRA image, or is empty.
    """
    out = np.full((size[0], size[1], 3), PAD_VALUE, dtype=np.uint8)
    return out, _fit_into(out, frame)


def _fit_into(out: NDArray[np.uint8], frame: NDArray[np.uint8]) -> Letterbox:
    """Resize the frame into ``out`` (rows, columns, 3), already filled with the padding gray."""
    bgr = as_bgr(frame)
    height, width = bgr.shape[:2]
    if height == 0 or width == 0:
        raise DetectorInputError("a frame is empty (0 pixels)")
    box = Letterbox.fit(height, width, (out.shape[0], out.shape[1]))
    new_w, new_h = box.resized
    if (new_w, new_h) != (width, height):
        bgr = np.asarray(cv2.resize(bgr, (new_w, new_h), interpolation=cv2.INTER_LINEAR), dtype=np.uint8)
    out[box.top : box.top + new_h, box.left : box.left + new_w] = bgr
    return box


def make_batch(
    frames: list[NDArray[np.uint8]], size: tuple[int, int], batch: int | None = None
) -> tuple[NDArray[np.float32], list[Letterbox]]:
    """The model's input for ``frames``: (B, 3, rows, columns) RGB float32 in 0..1, and each letterbox.

    Args:
        frames: BGR (or grey, or BGRA) uint8 frames, of any sizes.
        size: The model's input size (rows, columns).
        batch: The batch size B to fill (a fixed-batch model); the rows past the frames are padding
            gray. None: one row per frame.

    Raises:
        DetectorInputError: A frame is not an 8-bit grey, BGR or BGRA image.
    """
    n = len(frames) if batch is None else batch
    hwc = np.full((n, size[0], size[1], 3), PAD_VALUE, dtype=np.uint8)
    boxes = [_fit_into(hwc[i], frame) for i, frame in enumerate(frames)]
    chw = np.ascontiguousarray(hwc[..., ::-1].transpose(0, 3, 1, 2))
    return np.divide(chw, np.float32(255.0), dtype=np.float32), boxes
