"""Counting each bunch once: the offline stitching pass over a sequence's track rows."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.mot import ResultRow
from tracker import Closure, RowFrame, StitchResult, TrackerConfig, stitch
from tracker.boxes import xywh_to_xyxy

__all__ = ["stitch_rows"]


def stitch_rows(
    rows: Sequence[ResultRow],
    motions: Sequence[NDArray[np.float64]],
    config: TrackerConfig,
    image_size: tuple[int, int] | None = None,
    closures: Sequence[Closure] = (),
) -> tuple[list[ResultRow], StitchResult]:
    """Give the rows of tracklets that are one bunch one id (:func:`tracker.stitch.stitch`).

    Args:
        rows: MOT result rows (1-based frame, id, x, y, w, h, score); a score of 0 is a coasting box.
        motions: Every frame's camera motion (previous -> current 3x3), in frame order.
        config: ``stitch_distance``, ``stitch_size_ratio`` and ``iou_threshold`` are used.
        image_size: The frames' (width, height), so that boxes cut by the image border are told apart.
        closures: The tracker's loop closures (:attr:`tracker.AgriSORT.closures`): the row frame is
            aligned with them first (:meth:`tracker.RowFrame.align`).

    Returns:
        The rows with final ids (one row per id and frame: a matched box wins over a coasting one),
        and what was merged.
    """
    row = RowFrame()
    for m in motions:
        row.add(m, image_size)
    if closures:
        row.align(closures, config.align_linear_prior)
    arr = np.array([r[:6] for r in rows], dtype=np.float64).reshape(-1, 6)
    scores = np.array([r[6] for r in rows], dtype=np.float64)
    matched = scores > 0
    result = stitch(
        arr[matched, 0].astype(np.int64) - 1,
        arr[matched, 1].astype(np.int64),
        xywh_to_xyxy(arr[matched, 2:6]),
        row,
        config.stitch_distance,
        config.stitch_size_ratio,
        config.iou_threshold,
    )
    best: dict[tuple[int, int], ResultRow] = {}
    for f, i, x, y, w, h, s in rows:
        new = (f, result.final_id.get(i, i), x, y, w, h, s)
        key = (f, new[1])
        if key not in best or s > best[key][6]:
            best[key] = new
    return list(best.values()), result
