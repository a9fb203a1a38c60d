"""IoU between boxes, their visible fraction and the gated Hungarian assignment.

The box conversions live in :mod:`tracker.boxes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.lsap import linear_sum_assignment

__all__ = ["Assignment", "assign", "iou_matrix", "visible_fraction"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def iou_matrix(a: FloatArray, b: FloatArray) -> FloatArray:
    """Intersection over union of every box in ``a`` with every box in ``b``.

    Args:
        a: (N, 4) boxes [x1, y1, x2, y2].
        b: (M, 4) boxes [x1, y1, x2, y2].

    Returns:
        (N, M) IoU values in [0, 1]; degenerate boxes give 0.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    # np.maximum(x, 0.0) is np.clip(x, 0, None) to the bit (NaN and -0.0 included), at a fifth of the cost
    inter = np.maximum(iw, 0.0) * np.maximum(ih, 0.0)
    area_a = np.maximum(a[:, 2] - a[:, 0], 0.0) * np.maximum(a[:, 3] - a[:, 1], 0.0)
    area_b = np.maximum(b[:, 2] - b[:, 0], 0.0) * np.maximum(b[:, 3] - b[:, 1], 0.0)
    union = area_a[:, None] + area_b[None, :] - inter
    # inter / union where union > 0, else 0 (what np.where gives, without dividing by zero)
    out: FloatArray = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    return out


def visible_fraction(boxes: FloatArray, size: tuple[int, int] | None) -> FloatArray:
    """Fraction of each box's area inside the image.

    Args:
        boxes: (N, 4) boxes [x1, y1, x2, y2].
        size: (width, height) of the image; None: unknown, every box counts as fully visible.

    Returns:
        (N,) fractions in [0, 1]; boxes without area give 0.
    """
    if size is None or boxes.shape[0] == 0:
        return np.ones(boxes.shape[0])
    w, h = size
    cw = np.maximum(np.minimum(boxes[:, 2], w) - np.maximum(boxes[:, 0], 0), 0.0)
    ch = np.maximum(np.minimum(boxes[:, 3], h) - np.maximum(boxes[:, 1], 0), 0.0)
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    inside = cw * ch
    out: FloatArray = np.divide(inside, area, out=np.zeros_like(inside), where=area > 0)
    return out


@dataclass(frozen=True)
class Assignment:
    """The result of one association pass.

    Attributes:
        rows: Indices into the tracks of each match.
        cols: Indices into the detections of each match (same length as ``rows``).
        unmatched_rows: Track indices left unmatched.
        unmatched_cols: Detection indices left unmatched.
    """

    rows: IntArray
    cols: IntArray
    unmatched_rows: IntArray
    unmatched_cols: IntArray


def assign(similarity: FloatArray, threshold: float) -> Assignment:
    """Match rows to columns maximising total similarity, keeping pairs above a gate.

    The Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) runs on the whole
    matrix; pairs whose similarity is below ``threshold`` or not positive are then dropped,
    so two boxes that do not overlap are never matched. Every row and column ends up
    either in a match or in the unmatched lists, whatever the matrix's shape.

    Args:
        similarity: (N, M) similarity, e.g. IoU.
        threshold: Smallest similarity a match may have.

    Returns:
        The matches and the unmatched rows and columns, as index arrays into ``similarity``.
    """
    sim = np.asarray(similarity, dtype=np.float64)
    n, m = sim.shape
    if n == 0 or m == 0:
        empty = np.zeros(0, dtype=np.intp)
        return Assignment(empty, empty.copy(), np.arange(n, dtype=np.intp), np.arange(m, dtype=np.intp))
    allowed = (sim >= threshold) & (sim > 0)
    # pairs outside the gate count as no similarity at all: the total IoU of the kept matches is maximal
    cost = np.where(allowed, -sim, 0.0)
    rows, cols = linear_sum_assignment(cost)
    ok = allowed[rows, cols]
    rows, cols = rows[ok].astype(np.intp), cols[ok].astype(np.intp)
    row_free = np.ones(n, bool)
    row_free[rows] = False
    col_free = np.ones(m, bool)
    col_free[cols] = False
    return Assignment(rows, cols, row_free.nonzero()[0], col_free.nonzero()[0])
