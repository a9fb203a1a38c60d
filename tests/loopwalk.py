"""A walk out along a row of evenly spaced, identical bunches and back (loop-closing tests share it).

The camera walks out along the row and back. On the way back the camera motion it is given drifts, by a
chosen amount: at one bunch spacing the remembered bunches sit on their neighbours, which fit them as well
as the true ones do.
"""

from __future__ import annotations

import cv2
import numpy as np

from tracker import AgriSORT, KeyframeStore, RowFrame, TrackerConfig, stitch

W, H = 640, 360
SPACING = 150.0
BUNCH = (70.0, 110.0)
STEP = 12.0  # pixels per frame along the row
OUT = 120  # frames out; as many back
N_BUNCHES = 16  # in the row; the walk sees SEEN of them whole
SEEN = int((STEP * (OUT - 1) + W - 200 - BUNCH[0]) // SPACING) + 1


def scene(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A textured canopy panorama with ``N_BUNCHES`` identical bunches every ``SPACING`` px; their boxes."""
    rng = np.random.default_rng(seed)
    pano_w = int(W + STEP * OUT + 200)
    coarse = cv2.resize(rng.normal(0, 1, (H // 16 + 2, pano_w // 16 + 2)).astype(np.float32), (pano_w, H))
    fine = cv2.GaussianBlur(rng.normal(0, 1, (H, pano_w)).astype(np.float32), (0, 0), 1.2)
    grey = np.clip(100 + 30 * coarse + 45 * fine, 0, 255).astype(np.uint8)
    pano = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    xs = 200 + SPACING * np.arange(N_BUNCHES)
    top = np.full(N_BUNCHES, 120.0)
    boxes = np.column_stack([xs, top, xs + BUNCH[0], top + BUNCH[1]])
    for x1, y1, x2, y2 in boxes:  # every bunch the same purple ellipse
        cv2.ellipse(pano, (int((x1 + x2) / 2), int((y1 + y2) / 2)), (35, 55), 0, 0, 360, (110, 40, 90), -1)
    return pano, boxes


def walk_out_and_back(
    config: TrackerConfig, drift_px: float, store: KeyframeStore | None = None
) -> tuple[AgriSORT, list[np.ndarray], list[tuple]]:
    """Out and back along the row; on the way back the given motion drifts by ``drift_px`` in all.

    ``store``: where loop closing keeps its keyframes (default: in memory).
    Returns the tracker, each frame's given motion and every matched box (frame, id, box).
    """
    pano, world = scene()
    tracker = AgriSORT(config)
    if store is not None and tracker.loops is not None:
        tracker.loops.use_store(store)
    xs = np.concatenate([np.arange(OUT) * STEP, (OUT - 1 - np.arange(OUT)) * STEP])
    motions, matched = [], []
    for k, x in enumerate(xs):
        frame = np.ascontiguousarray(pano[:, int(x) : int(x) + W])
        truth = np.eye(3)
        if k:
            truth[0, 2] = xs[k - 1] - x  # the image moves against the camera
        given = truth.copy()
        if k >= OUT:
            given[0, 2] += drift_px / OUT
        boxes = world - [x, 0, x, 0]
        seen = (boxes[:, 0] >= 0) & (boxes[:, 2] <= W)
        t = tracker.update(boxes[seen], np.full(int(seen.sum()), 0.9), frame, timestamp=k / 15, motion=given)
        motions.append(given)
        for i, box, c in zip(t.ids, t.boxes, t.coasting, strict=True):
            if not c:
                matched.append((k, int(i), box))
        matched.extend((b.frame_index, b.track_id, b.box) for b in t.backfill)
    return tracker, motions, matched


def count_walk(tracker: AgriSORT, motions: list[np.ndarray], matched: list[tuple], align: bool) -> int:
    row = RowFrame()
    for m in motions:
        row.add(m, (W, H))
    if align:
        row.align(tracker.closures)
    frames = np.array([f for f, _, _ in matched])
    ids = np.array([i for _, i, _ in matched])
    boxes = np.array([b for _, _, b in matched])
    return stitch(frames, ids, boxes, row).tracks_after
