"""Arrays that grow by doubling: one row per frame or keyframe kept without a small array per row."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["with_room"]

_FIRST = 64
"""Rows of a first allocation."""


def with_room(rows: NDArray[np.float64], used: int) -> NDArray[np.float64]:
    """``rows`` with room for row ``used`` (its first ``used`` rows kept): itself, or a copy twice as long."""
    if used < len(rows):
        return rows
    grown = max(_FIRST, 2 * used)
    return np.concatenate([rows, np.zeros((grown - len(rows), *rows.shape[1:]), rows.dtype)])
