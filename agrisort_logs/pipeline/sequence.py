"""Sequence in, tracks out: the MOT-format tracking run behind ``agrisort-logs track``."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.count import stitch_rows
from agrisort_logs.errors import FrameError, SequenceError
from agrisort_logs.mot import (
    FrameDetections,
    ResultRow,
    SequenceInfo,
    frame_paths,
    read_detections,
    write_results,
)
from agrisort_logs.recording.imagedecode import decode_encoded, flush_stderr
from tracker import AgriSORT, BackfilledBox, Closure, Merge, TrackerConfig, Tracks
from tracker.base import MotionSource
from tracker.boxes import xyxy_to_xywh

__all__ = [
    "FrameMotion",
    "SequenceRun",
    "backfill_rows",
    "check_declared_frames",
    "iter_frames",
    "read_frame",
    "track_frames",
    "track_sequence",
    "tracks_to_rows",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameMotion:
    """The camera motion the tracker applied in one frame.

    Attributes:
        frame: 1-based frame number.
        matrix: 3x3 transform from the previous frame's pixels to this frame's.
        ok: False where the estimate failed (a fallback was used).
        source: How the motion was obtained.
    """

    frame: int
    matrix: NDArray[np.float64]
    ok: bool
    source: MotionSource


@dataclass
class SequenceRun:
    """What one tracking run did.

    Attributes:
        name: Sequence name.
        frames: Frames tracked.
        tracks: Track IDs given out.
        tracker_seconds: Time spent in the tracker (camera motion included, decoding excluded).
        decode_seconds: Time spent reading and decoding images.
        motion_failures: Frames whose camera-motion estimate failed (fallback used).
        skipped_frames: Image files that could not be read or decoded (tracked without an image).
        rows: The MOT result rows.
        motion: Every frame's camera motion, in frame order.
        tracks_before_stitching: Track IDs before the offline stitching pass.
        merges: The tracklets the stitching pass joined (which id became which).
        stitch_seconds: Time spent stitching (the row frame's global alignment included).
        closures: The loop closures the tracker accepted (``config.loop_closure``), in frame order.
        output: The results file, when one was written.
    """

    name: str
    frames: int = 0
    tracks: int = 0
    tracker_seconds: float = 0.0
    decode_seconds: float = 0.0
    motion_failures: int = 0
    skipped_frames: list[str] = field(default_factory=list)
    rows: list[ResultRow] = field(default_factory=list)
    motion: list[FrameMotion] = field(default_factory=list)
    tracks_before_stitching: int = 0
    merges: list[Merge] = field(default_factory=list)
    stitch_seconds: float = 0.0
    closures: list[Closure] = field(default_factory=list)
    output: Path | None = None

    @property
    def tracker_fps(self) -> float:
        """Frames per second of the tracker alone, the offline stitching pass included."""
        spent = self.tracker_seconds + self.stitch_seconds
        return self.frames / spent if spent > 0 else float("inf")


def read_frame(path: Path) -> NDArray[np.uint8]:
    """Read and decode one image file as BGR, strictly (a JPEG that libjpeg finds corrupt is an error).

    Raises:
        FrameError: The file cannot be read, is empty, or does not decode cleanly.
    """
    try:
        data = path.read_bytes()
    except OSError as err:
        raise FrameError(f"cannot read the file ({err.strerror or err})") from err
    if not data:
        raise FrameError("the file is empty")
    return decode_encoded(data, cv2.IMREAD_COLOR)


def check_declared_frames(info: SequenceInfo, upto: int | None = None) -> None:
    """Bound the frames seqinfo.ini declares by the images the sequence holds, before any is read.

    seqLength (or ``upto``, the frames to be read, where fewer) may not pass the highest-numbered image
    (``NNNNNN<imExt>`` in imDir), and there must be an image per 1000 of its frames: a few missing or
    corrupt images are tracked without them, but a seqLength of billions never lists billions of paths.

    Raises:
        SequenceError: seqLength is below 1 or beyond what the images hold, or frameRate is no rate.
    """
    ini, folder = info.path / "seqinfo.ini", info.path / info.im_dir
    if not 0.01 <= info.frame_rate <= 10_000:
        raise SequenceError(f"{ini}: frameRate={info.frame_rate:g}; give frames per second (0.01 to 10000)")
    if info.length < 1:
        raise SequenceError(f"{ini}: seqLength={info.length}; it must be 1 or more")
    frames = info.length if upto is None else max(0, min(upto, info.length))
    last = count = 0
    try:
        with os.scandir(folder) as entries:
            for entry in entries:
                stem, ext = os.path.splitext(entry.name)
                if ext == info.im_ext and stem.isdigit() and len(stem) <= 12:
                    last, count = max(last, int(stem)), count + 1
    except OSError as err:
        raise SequenceError(f"{folder}: cannot list the images ({err.strerror or err})") from err
    if frames > last or frames > 1000 * count:
        raise SequenceError(
            f"{ini}: seqLength={info.length}, but {folder} holds {count} images (the last one frame {last}); "
            "fix seqLength (the number of frames)"
        )


def iter_frames(info: SequenceInfo, run: SequenceRun) -> Iterator[NDArray[np.uint8] | None]:
    """Decode the sequence's images in order; an unreadable or corrupt one yields None, named in ``run``."""
    for path in frame_paths(info):
        t0 = time.perf_counter()
        try:
            img = read_frame(path)
        except FrameError as err:
            run.decode_seconds += time.perf_counter() - t0
            log.warning("%s: cannot read or decode the image (%s); tracking this frame without it", path, err)
            run.skipped_frames.append(str(path))
            yield None
            continue
        run.decode_seconds += time.perf_counter() - t0
        yield img
    flush_stderr()


def tracks_to_rows(tracks: Tracks) -> list[ResultRow]:
    """MOT result rows (1-based frames, top-left x, y, w, h) of one update's tracks and backfill.

    A coasting track's row has score 0: no detection supported it in that frame.
    """
    out: list[ResultRow] = []
    f = tracks.frame_index + 1
    xywh = xyxy_to_xywh(tracks.boxes)
    for i, (x, y, w, h), s, c in zip(tracks.ids, xywh.tolist(), tracks.scores, tracks.coasting, strict=True):
        out.append((f, int(i), x, y, w, h, 0.0 if c else float(s)))
    out.extend(backfill_rows(tracks.backfill))
    return out


def backfill_rows(boxes: Iterable[BackfilledBox]) -> list[ResultRow]:
    """MOT result rows of backfilled boxes (``Tracks.backfill``, or :meth:`tracker.AgriSORT.finish`'s)."""
    out: list[ResultRow] = []
    for b in boxes:
        x, y, w, h = xyxy_to_xywh(b.box)[0].tolist()
        out.append((b.frame_index + 1, b.track_id, x, y, w, h, b.score))
    return out


def track_frames(
    tracker: AgriSORT,
    frames: Iterator[NDArray[np.uint8] | None],
    detections: dict[int, FrameDetections],
    info: SequenceInfo,
    run: SequenceRun,
    progress: bool = False,
) -> None:
    """Feed frames and their detections to the tracker, then end it; rows and timings go to ``run``.

    The rows include the boxes of the tracks the end of the sequence confirms
    (:meth:`tracker.AgriSORT.finish`), as the backfilled boxes of tracks confirmed along the way.
    """
    size = (info.width, info.height)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=info.length, desc=info.name, unit="frame", leave=False)
    for k, frame in enumerate(frames, start=1):
        det = detections.get(k, FrameDetections.empty())
        t0 = time.perf_counter()
        tracks = tracker.update(
            det.boxes, det.scores, frame, timestamp=(k - 1) / info.frame_rate, image_size=size
        )
        run.tracker_seconds += time.perf_counter() - t0
        run.rows.extend(tracks_to_rows(tracks))
        run.motion.append(FrameMotion(k, tracks.motion.matrix, tracks.motion.ok, tracks.motion_source))
        run.frames += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    t0 = time.perf_counter()  # the end of the sequence: the tracks it cut short (end_confirm)
    run.rows.extend(backfill_rows(tracker.finish()))
    run.tracker_seconds += time.perf_counter() - t0
    run.tracks = tracker.track_count
    run.motion_failures = tracker.motion_failures


def track_sequence(
    info: SequenceInfo,
    out_dir: Path | None,
    config: TrackerConfig,
    *,
    progress: bool = False,
    detections_file: Path | None = None,
) -> SequenceRun:
    """Track one MOT sequence and write ``out_dir/<name>.txt``.

    Args:
        info: The sequence.
        out_dir: Where the results file goes; None writes nothing.
        config: Tracker options; its fps is replaced by the sequence's frame rate.
        progress: Show a progress bar.
        detections_file: Detections to use instead of ``det/det.txt``.

    Returns:
        The run's counts, timings and rows.
    """
    from dataclasses import replace

    check_declared_frames(info)
    dets = read_detections(detections_file or info.path / "det" / "det.txt", info.length)
    tracker = AgriSORT(replace(config, fps=info.frame_rate))
    run = SequenceRun(info.name)
    track_frames(tracker, iter_frames(info, run), dets, info, run, progress)
    run.tracks_before_stitching = run.tracks
    run.closures = list(tracker.closures)
    if config.offline_stitch:
        t0 = time.perf_counter()
        run.rows, stitched = stitch_rows(
            run.rows, [m.matrix for m in run.motion], config, (info.width, info.height), run.closures
        )
        run.stitch_seconds = time.perf_counter() - t0
        run.tracks = stitched.tracks_after
        run.merges = stitched.merges
    if out_dir is not None:
        run.output = out_dir / f"{info.name}.txt"
        write_results(run.output, run.rows)
    return run
