"""Re-registration against the remembered bunches: a loop closure on the map of static objects.

When the camera comes back along the row, the remembered tracks were carried there by the chained camera
motion, which has drifted since they were last seen. Bunches do not move, so the offset that brings
several remembered tracks onto free detections at once is that drift: one bunch could match a neighbour
by chance, but several agreeing on one offset are the row seen again. :func:`map_offset` finds the
offset with the most support (a consensus over every track-detection pair, as RANSAC would do for a
translation) and the tracker shifts its remembered tracks by it before it re-finds them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["map_offset"]

FloatArray = NDArray[np.float64]


def map_offset(
    tracks: FloatArray,
    detections: FloatArray,
    min_support: int = 3,
    max_shift: float = 1.5,
    tolerance: float = 0.3,
    max_size_ratio: float = 2.0,
) -> FloatArray | None:
    """The image offset that best brings remembered tracks onto detections, or None without consensus.

    Args:
        tracks: (R, 4) remembered tracks' predicted [xc, yc, w, h] in this frame.
        detections: (F, 4) free detections' [xc, yc, w, h].
        min_support: Tracks that must land on a detection under one offset for it to count.
        max_shift: Largest offset tried, in the track's box sizes (width and height each).
        tolerance: Largest distance of a supporting track from its detection after the shift, in box
            sizes (mean of the two).
        max_size_ratio: Largest ratio of a track's and its detection's widths (and heights).

    Returns:
        The (2,) offset in pixels (the median of its supporters' residuals), or None.
    """
    t = np.asarray(tracks, dtype=np.float64).reshape(-1, 4)
    d = np.asarray(detections, dtype=np.float64).reshape(-1, 4)
    if len(t) < min_support or len(d) < min_support:
        return None
    ratio = d[None, :, 2:] / np.maximum(t[:, None, 2:], 1e-9)  # (R, F, 2)
    alike = np.all((ratio <= max_size_ratio) & (ratio >= 1 / max_size_ratio), axis=2)
    residual = d[None, :, :2] - t[:, None, :2]  # (R, F, 2): the offset that puts track r on detection f
    size = (t[:, None, 2:] + d[None, :, 2:]) / 2
    near = alike & np.all(np.abs(residual) <= max_shift * t[:, None, 2:], axis=2)
    cand = residual[near]  # (K, 2)
    if not len(cand):
        return None
    # after each candidate shift, which tracks land on a like-sized detection (K, R, F)
    moved = t[None, :, None, :2] + cand[:, None, None, :] - d[None, None, :, :2]
    lands = np.all(np.abs(moved) <= tolerance * size[None], axis=3) & alike[None]
    support = lands.any(axis=2).sum(axis=1)  # each track counts once
    best = int(np.argmax(support))
    if support[best] < min_support:
        return None
    r, f = np.nonzero(lands[best])
    out: FloatArray = np.median(residual[r, f], axis=0)
    return out
