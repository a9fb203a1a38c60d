"""Checking detections before the tracker sees them: a bad box is dropped and counted, never fatal."""

from __future__ import annotations

import numpy as np

from agrisort_logs.detect.base import Detections

__all__ = ["ABSURD_FACTOR", "DROP_REASONS", "valid_detections"]

ABSURD_FACTOR = 4.0
"""A box wider or taller than this many times the image is absurd (a detector's garbage)."""

DROP_REASONS = ("not finite", "empty or negative size", "absurd size", "outside the image")
"""Why a detection is dropped, in the order the checks run."""


def valid_detections(d: Detections, width: int, height: int) -> tuple[Detections, dict[str, int]]:
    """The detections fit to track, and how many were dropped for each reason.

    A detection is dropped when its box or score is NaN or infinite, its width or height is zero or
    negative, it is more than :data:`ABSURD_FACTOR` times the image's size, or it lies wholly outside
    the image (``width`` x ``height`` pixels).

    Args:
        d: One frame's detections, boxes [x1, y1, x2, y2] in pixels.
        width: The image's width in pixels.
        height: The image's height in pixels.

    Returns:
        The kept detections (the same object when none is dropped) and the dropped counts by reason.
    """
    n = len(d.scores)
    if n == 0 or d.boxes.shape != (n, 4):
        return d, {}
    b = d.boxes
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(b).all(axis=1) & np.isfinite(d.scores)
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        empty = finite & ~((w > 0) & (h > 0))
        absurd = finite & ~empty & ((w > ABSURD_FACTOR * width) | (h > ABSURD_FACTOR * height))
        off = (b[:, 2] <= 0) | (b[:, 3] <= 0) | (b[:, 0] >= width) | (b[:, 1] >= height)
        outside = finite & ~empty & ~absurd & off
    bad = [~finite, empty, absurd, outside]
    keep = ~(bad[0] | bad[1] | bad[2] | bad[3])
    if keep.all():
        return d, {}
    counts = {reason: int(m.sum()) for reason, m in zip(DROP_REASONS, bad, strict=True) if m.any()}
    kept = keep.tolist()
    classes = [c for c, k in zip(d.class_ids, kept, strict=True) if k] if len(d.class_ids) == n else []
    return Detections(b[keep], d.scores[keep], classes), counts
