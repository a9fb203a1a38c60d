"""A camera's tracks held until the whole recording is tracked, then given their stitched ids.

During the pass each tracked frame is spooled to a file (its reported tracks, backfilled boxes and where
its messages go), and only what stitching needs stays in memory: every matched box's frame, id and box,
the row frame, and per frame the earliest frame its backfilled boxes go to. :meth:`HeldTracks.replay`
then yields every frame again with the final ids, in the order it was tracked, for the writers, with the
boxes backfilled into it later (when their track was confirmed) among its tracks: the messages of a
frame show every box tracks.parquet has for it. A frame waits only until the last frame that backfills
into it has been read back (a few frames: the confirmation delay), so the replay holds a short window,
never the recording. A coasting box whose final id has a matched box in that frame (the two tracklets of
one bunch overlapping by a coasting tail) is dropped. The boxes of the tracks the end of the recording
confirms (:meth:`tracker.AgriSORT.finish`, given to :meth:`HeldTracks.end`) are stitched and placed into
their own frames the same way.
"""

from __future__ import annotations

import pickle
from array import array
from collections import deque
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
            Replayed, the tracks also hold the boxes backfilled into this frame (matched, det_index -1),
            and ``backfill`` is empty (it keeps only a box whose frame was not held).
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
        # each matched box's tracker frame index, id and box, in growing arrays (a few small numpy arrays
        # a frame would cost about 700 bytes a frame on their own: 75 MB an hour)
        self._frames = array("q")
        self._ids = array("q")
        self._boxes = array("f")  # x1, y1, x2, y2 of each
        self._tracker_frames = 0
        self._reach = array("q")  # per frame: the earliest tracker frame its backfilled boxes go to
        self._end: list[BackfilledBox] = []  # the boxes of the tracks confirmed at the end

    def add(self, held: HeldFrame) -> None:
        """Spool one tracked frame and keep its matched boxes for stitching."""
        if self._fh is None:
            raise ValueError(f"{self.spool}: already replayed")
        t = held.tracks
        k = t.frame_index
        matched = ~t.coasting
        self._frames.frombytes(np.full(int(matched.sum()), k, np.int64).tobytes())
        self._ids.frombytes(np.asarray(t.ids[matched], np.int64).tobytes())
        self._boxes.frombytes(np.asarray(t.boxes[matched], np.float32).tobytes())
        self._keep(t.backfill)
        self._tracker_frames += 1
        self._reach.append(min((b.frame_index for b in t.backfill), default=k))
        pickle.dump(held, self._fh, protocol=pickle.HIGHEST_PROTOCOL)

    def end(self, boxes: list[BackfilledBox]) -> None:
        """Keep the boxes of the tracks the end of the recording confirmed (:meth:`tracker.AgriSORT.finish`).

        Call it after the last :meth:`add` and before :meth:`stitch`: the boxes are stitched like the
        others and replayed into their own frames, which are all held (they are the last few).
        """
        if self._fh is None:
            raise ValueError(f"{self.spool}: already replayed")
        self._keep(boxes)
        self._end.extend(boxes)

    def _keep(self, boxes: list[BackfilledBox]) -> None:
        """Keep backfilled boxes (frame, id, box) for stitching, beside the matched ones."""
        if not boxes:
            return
        self._frames.frombytes(np.array([b.frame_index for b in boxes], np.int64).tobytes())
        self._ids.frombytes(np.array([b.track_id for b in boxes], np.int64).tobytes())
        self._boxes.frombytes(np.array([b.box for b in boxes], np.float32).reshape(-1, 4).tobytes())

    def stitch(self, config: TrackerConfig) -> StitchResult:
        """Decide the final ids (:func:`tracker.stitch.stitch` in the row frame).

        Without ``config.offline_stitch`` every tracklet keeps its id (the frames are held only to place
        their backfilled boxes).
        """
        frames = np.frombuffer(self._frames, np.int64)  # empty arrays give empty (0,) views
        ids = np.frombuffer(self._ids, np.int64)
        boxes = np.frombuffer(self._boxes, np.float32).reshape(-1, 4)  # widened by the row frame, in chunks
        if not config.offline_stitch:
            n = len(np.unique(ids))
            self._matched = np.unique(frames * _KEY + ids)
            return StitchResult(final_id={}, merges=[], tracks_before=n, tracks_after=n)
        result = stitch(
            frames,
            ids,
            boxes,
            self.row,
            config.stitch_distance,
            config.stitch_size_ratio,
            config.iou_threshold,
        )
        self._matched = np.unique(frames * _KEY + _mapped(ids, result.final_id))
        return result

    def replay(self, result: StitchResult) -> Iterator[HeldFrame]:
        """Every spooled frame again, in order, with the final ids and the boxes backfilled into it."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        final = result.final_id
        reach = np.frombuffer(self._reach, np.int64) if len(self._reach) else np.zeros(0, np.int64)
        # after[p]: the earliest frame any frame read after the p-th backfills into, or the boxes of the
        # end (the tracks confirmed by end_confirm) go to (none: +inf)
        end = min((b.frame_index for b in self._end), default=np.iinfo(np.int64).max)
        after = np.minimum.accumulate(np.append(reach, end)[::-1])[::-1][1:]
        window: deque[HeldFrame] = deque()  # read back, waiting for boxes backfilled into them
        placed: dict[int, list[BackfilledBox]] = {}  # by tracker frame index, for the frames waiting
        with self.spool.open("rb") as fh:
            for p in range(self._tracker_frames):
                held: HeldFrame = pickle.load(fh)  # our own spool, written above
                tracks, order = self._final(held.tracks, final)
                sizes = None if held.sizes is None else held.sizes[order]
                left = []  # a box whose frame is not held stays with the frame that reported it
                for b in tracks.backfill:
                    if b.frame_index in placed:
                        placed[b.frame_index].append(b)
                    else:
                        left.append(b)
                window.append(replace(held, tracks=replace(tracks, backfill=left), sizes=sizes))
                placed[tracks.frame_index] = []
                while window and window[0].tracks.frame_index < after[p]:
                    done = window.popleft()
                    yield _with_backfilled(done, placed.pop(done.tracks.frame_index))
        for b in self._end:  # their frames, the last few tracked, are all still waiting in the window
            placed[b.frame_index].append(
                BackfilledBox(b.frame_index, final.get(b.track_id, b.track_id), b.box, b.score)
            )
        while window:
            done = window.popleft()
            yield _with_backfilled(done, placed.pop(done.tracks.frame_index))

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
        """Close and remove the spool, and let the held boxes and the row frame go.

        The replay is over; counting, which comes next, peaks with the recording's length too.
        """
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.spool.unlink(missing_ok=True)
        self._frames, self._ids, self._boxes, self._reach = array("q"), array("q"), array("f"), array("q")
        self._matched = np.zeros(0, np.int64)
        self._end = []
        self.row = RowFrame()  # the caller's row frame is not held here past the replay either


def _mapped(ids: NDArray[np.int64], final: dict[int, int]) -> NDArray[np.int64]:
    """Each id's final id (its own where ``final`` has none), without a Python object per box."""
    if not final or not len(ids):
        return ids.copy()
    keys = np.fromiter(final.keys(), np.int64, len(final))
    values = np.fromiter(final.values(), np.int64, len(final))
    order = np.argsort(keys)
    keys, values = keys[order], values[order]
    at = np.minimum(np.searchsorted(keys, ids), len(keys) - 1)
    return np.where(keys[at] == ids, values[at], ids)


def _with_backfilled(held: HeldFrame, boxes: list[BackfilledBox]) -> HeldFrame:
    """The frame with the boxes backfilled into it among its tracks (matched, by id; no depth)."""
    t = held.tracks
    have = {int(i) for i in t.ids}
    extra = []
    for b in boxes:
        if b.track_id not in have:  # one box per track and frame
            have.add(b.track_id)
            extra.append(b)
    if not extra:
        return held
    n = len(extra)
    ids = np.concatenate([t.ids.astype(np.int64), np.array([b.track_id for b in extra], np.int64)])
    order = np.argsort(ids, kind="stable")
    boxes_ = np.concatenate([t.boxes, np.array([b.box for b in extra], np.float64).reshape(n, 4)])
    scores = np.concatenate([t.scores, np.array([b.score for b in extra], np.float64)])
    tracks = replace(
        t,
        ids=ids[order],
        boxes=boxes_[order],
        scores=scores[order],
        coasting=np.concatenate([t.coasting, np.zeros(n, bool)])[order],
        det_index=np.concatenate([t.det_index, np.full(n, -1, np.int64)])[order],
    )
    sizes = held.sizes
    if sizes is not None:
        sizes = np.concatenate([sizes, np.full((n, 3), np.nan, np.float32)])[order]
    return replace(held, tracks=tracks, sizes=sizes)
