"""A camera's tracks held until the whole recording is tracked, then given their stitched ids.

During the pass each tracked frame is spooled to a file (its reported tracks, backfilled boxes and where
its messages go), and only what stitching needs stays in memory: every matched box's frame, id and box,
and the row frame. :meth:`HeldTracks.replay` then yields every frame again with the final ids, in the
order it was tracked, for the writers. A coasting box whose final id has a matched box in that frame
(the two tracklets of one bunch overlapping by a coasting tail) is dropped.
"""

from __future__ import annotations

import pickle
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from tracker import BackfilledBox, RowFrame, StitchResult, TrackerConfig, Tracks, stitch

__all__ = ["HeldFrame", "HeldTracks"]

_KEY = 1 << 24  # frame index * _KEY + final id: one int64 per (frame, id)


@dataclass(frozen=True)
class HeldFrame:
    """One tracked frame, as the writers need it.

    Attributes:
        frame_index: The frame's index in image order.
        log_time: The image message's log time.
        stamp_ns: Its header stamp.
        frame_id: Its header frame id.
        tracks: The reported tracks (final ids once replayed); backfilled boxes carry frame indexes.
        earlier: (frame index, stamp) of the backfilled boxes' frames, by tracker frame index.
        sizes: (M, 3) depth_m, width_cm, height_cm of each reported track (NaN: unknown), or None.
    """

    frame_index: int
    log_time: int
    stamp_ns: int
    frame_id: str
    tracks: Tracks
    earlier: dict[int, tuple[int, int]]
    sizes: NDArray[np.float32] | None = None


class HeldTracks:
    """Spools one camera's tracked frames and stitches them at the end.

    Args:
        spool: A file to spool to (in the run's staging folder; removed by :meth:`close`).
        row: The camera's row frame, which the caller extends by one frame before each :meth:`add`.
    """

    def __init__(self, spool: Path, row: RowFrame) -> None:
        self.spool = spool
        self._fh: BinaryIO | None = spool.open("wb")
        self.row = row
        self._frames: list[NDArray[np.int64]] = []  # tracker frame index of each matched box
        self._ids: list[NDArray[np.int64]] = []
        self._boxes: list[NDArray[np.float32]] = []
        self._tracker_frames = 0

    def add(self, held: HeldFrame) -> None:
        """Spool one tracked frame and keep its matched boxes for stitching."""
        if self._fh is None:
            raise ValueError(f"{self.spool}: already replayed")
        t = held.tracks
        k = t.frame_index
        matched = ~t.coasting
        frames = [
            np.full(int(matched.sum()), k, np.int64),
            np.array([b.frame_index for b in t.backfill], np.int64),
        ]
        self._frames.extend(frames)
        self._ids.extend(
            [t.ids[matched].astype(np.int64), np.array([b.track_id for b in t.backfill], np.int64)]
        )
        bf = np.array([b.box for b in t.backfill], np.float32).reshape(-1, 4)
        self._boxes.extend([t.boxes[matched].astype(np.float32), bf])
        self._tracker_frames += 1
        pickle.dump(held, self._fh, protocol=pickle.HIGHEST_PROTOCOL)

    def stitch(self, config: TrackerConfig) -> StitchResult:
        """Decide the final ids (:func:`tracker.stitch.stitch` in the row frame)."""
        frames = np.concatenate(self._frames) if self._frames else np.zeros(0, np.int64)
        ids = np.concatenate(self._ids) if self._ids else np.zeros(0, np.int64)
        boxes = np.concatenate(self._boxes).astype(np.float64) if self._boxes else np.zeros((0, 4))
        result = stitch(
            frames,
            ids,
            boxes,
            self.row,
            config.stitch_distance,
            config.stitch_size_ratio,
            config.iou_threshold,
        )
        finals = np.array([result.final_id.get(int(i), int(i)) for i in ids], np.int64)
        self._matched = np.unique(frames * _KEY + finals)
        return result

    def replay(self, result: StitchResult) -> Iterator[HeldFrame]:
        """Every spooled frame again, in order, with the final ids."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        final = result.final_id
        with self.spool.open("rb") as fh:
            for _ in range(self._tracker_frames):
                held: HeldFrame = pickle.load(fh)  # our own spool, written above
                tracks, order = self._final(held.tracks, final)
                sizes = None if held.sizes is None else held.sizes[order]
                yield replace(held, tracks=tracks, sizes=sizes)

    def _final(self, t: Tracks, final: dict[int, int]) -> tuple[Tracks, NDArray[np.intp]]:
        """The frame's tracks with final ids, and which of the reported ones they are, in their order."""
        ids = np.array([final.get(int(i), int(i)) for i in t.ids], np.int64)
        keys = t.frame_index * _KEY + ids
        at = np.minimum(np.searchsorted(self._matched, keys), max(len(self._matched) - 1, 0))
        present = (self._matched[at] == keys) if len(self._matched) else np.zeros(len(keys), bool)
        taken = present & t.coasting  # a coasting tail where its bunch is matched in this frame
        keep = ~taken
        seen: set[int] = set()
        for j in np.flatnonzero(keep):
            if int(ids[j]) in seen:
                keep[j] = False
            seen.add(int(ids[j]))
        order = np.flatnonzero(keep)
        order = order[np.argsort(ids[order], kind="stable")]
        backfill = [
            BackfilledBox(b.frame_index, final.get(b.track_id, b.track_id), b.box, b.score)
            for b in t.backfill
        ]
        return replace(
            t,
            ids=ids[order],
            boxes=t.boxes[order],
            scores=t.scores[order],
            coasting=t.coasting[order],
            det_index=t.det_index[order],
            backfill=backfill,
        ), order

    def close(self) -> None:
        """Close and remove the spool."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.spool.unlink(missing_ok=True)
