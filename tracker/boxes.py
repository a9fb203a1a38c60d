"""Box conversions: the one place the tracker turns one box layout into another.

Three layouts occur, each as an (N, 4) float64 array, one box per row, in pixels:

- ``xyxy``: [x1, y1, x2, y2], the top-left and bottom-right corners (what the tracker takes
  and reports);
- ``xywh``: [x, y, w, h], the top-left corner and the size (the MOT text format);
- ``cxcywh``: [xc, yc, w, h], the centre and the size (the Kalman filter's state).

Every function accepts anything ``numpy.asarray`` turns into 4 numbers per box (a single
box of shape (4,) gives one row) and returns a new (N, 4) float64 array.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["cxcywh_to_xyxy", "xywh_to_xyxy", "xyxy_to_cxcywh", "xyxy_to_xywh"]

FloatArray = NDArray[np.float64]


def _rows(boxes: ArrayLike) -> FloatArray:
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def xywh_to_xyxy(boxes: ArrayLike) -> FloatArray:
    """Convert [x, y, w, h] (top-left origin) to [x1, y1, x2, y2].

    Args:
        boxes: (N, 4) or (4,) boxes [x, y, w, h].

    Returns:
        (N, 4) boxes [x1, y1, x2, y2] with x2 = x + w and y2 = y + h.
    """
    b = _rows(boxes)
    return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:]], axis=1)


def xyxy_to_xywh(boxes: ArrayLike) -> FloatArray:
    """Convert [x1, y1, x2, y2] to [x, y, w, h] (top-left origin).

    Args:
        boxes: (N, 4) or (4,) boxes [x1, y1, x2, y2].

    Returns:
        (N, 4) boxes [x, y, w, h] with w = x2 - x1 and h = y2 - y1.
    """
    b = _rows(boxes)
    return np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1)


def xyxy_to_cxcywh(boxes: ArrayLike) -> FloatArray:
    """Convert [x1, y1, x2, y2] to the filter's [xc, yc, w, h].

    Args:
        boxes: (N, 4) or (4,) boxes [x1, y1, x2, y2].

    Returns:
        (N, 4) boxes [xc, yc, w, h] with xc = x1 + w / 2 and yc = y1 + h / 2.
    """
    b = _rows(boxes)
    wh = b[:, 2:] - b[:, :2]
    return np.concatenate([b[:, :2] + wh / 2, wh], axis=1)


def cxcywh_to_xyxy(boxes: ArrayLike) -> FloatArray:
    """Convert the filter's [xc, yc, w, h] to [x1, y1, x2, y2].

    Args:
        boxes: (N, 4) or (4,) boxes [xc, yc, w, h].

    Returns:
        (N, 4) boxes [x1, y1, x2, y2] with x1 = xc - w / 2 and x2 = xc + w / 2.
    """
    b = _rows(boxes)
    half = b[:, 2:] / 2
    return np.concatenate([b[:, :2] - half, b[:, :2] + half], axis=1)
