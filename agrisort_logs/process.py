"""``agrisort-logs process``: a recording in; annotated recording, Parquet tables and a summary out.

One pass over the recording in log-time order. Every message is copied to the annotated output as it is
read; each camera's image messages wait (as compressed bytes, a bounded number of them) until their
detections are known, are decoded on a worker thread while the main thread reads on, and are then
tracked, each camera by its own :class:`tracker.AgriSORT`. The tracks go out as ImageAnnotations and
Detection2DArray messages logged at their image's log time, and as rows of ``tracks.parquet``.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agrisort_logs import __version__
from agrisort_logs.annotated import AnnotatedWriter, BagWriter, McapWriter
from agrisort_logs.decoding import MessageDecoder
from agrisort_logs.errors import EncodingError, FrameError, MessageError, OutputError
from agrisort_logs.files import temp_beside
from agrisort_logs.images import (
    IMAGE_TYPES,
    DecodedFrame,
    ImageMessage,
    decode_image,
    image_message,
    jpeg_size,
    reduction_for,
)
from agrisort_logs.mot import FrameDetections, read_detections
from agrisort_logs.recording import RawMessage, Recording, TopicInfo, open_recording, recording_stem
from agrisort_logs.rosmsgs import (
    ANNOTATIONS_TYPE,
    DETECTIONS_TYPE,
    decode_detections,
    encode_annotations,
    encode_detections,
    make_typestore,
)
from agrisort_logs.tables import DETECTIONS_SCHEMA, TRACKS_SCHEMA, TableWriter
from agrisort_logs.topics import detection_topics, pick_cameras
from tracker import AgriSORT, TrackerConfig, Tracks

__all__ = ["CameraSummary", "ProcessOptions", "ProcessSummary", "process_recording"]

log = logging.getLogger(__name__)

_EMPTY_BOXES = np.zeros((0, 4))
_EMPTY_SCORES = np.zeros(0)


@dataclass
class ProcessOptions:
    """What ``process`` does with a recording.

    Attributes:
        image_topics: Cameras to process (empty: the recording's only colour image topic).
        detections_topics: Detection2DArray topic per image topic (key "" means the only camera).
        detections_files: MOT det.txt file per image topic (key "" means the only camera).
        config: Tracker settings (its fps is used only where frames have no stamps).
        max_pending: Frames of one camera held while waiting for their detections message.
        max_pending_bytes: Bytes of image data of one camera held while waiting (raw images are big).
        decode_workers: Threads that decode images (0: decode on the main thread).
        fast_decode: Decode JPEGs straight to grey at a reduced scale that still covers the camera-motion
            working width (False: full-size decode, which the estimator then shrinks).
        progress: Show a progress bar.
    """

    image_topics: list[str] = field(default_factory=list)
    detections_topics: dict[str, str] = field(default_factory=dict)
    detections_files: dict[str, Path] = field(default_factory=dict)
    config: TrackerConfig = field(default_factory=lambda: TrackerConfig.preset("default"))
    max_pending: int = 64
    max_pending_bytes: int = 64 << 20
    decode_workers: int = 1
    fast_decode: bool = True
    progress: bool = False


@dataclass
class CameraSummary:
    """What happened to one image topic."""

    image_topic: str
    msgtype: str
    detections_source: str
    annotations_topic: str
    tracks_topic: str
    width: int = 0
    height: int = 0
    frames_read: int = 0
    frames_decoded: int = 0
    frames_skipped: int = 0
    skipped: list[dict[str, Any]] = field(default_factory=list)
    frames_without_detections: int = 0
    detections: int = 0
    tracks: int = 0
    track_rows: int = 0
    motion_failures: int = 0


@dataclass
class ProcessSummary:
    """The run, as written to summary.json."""

    recording: str
    kind: str
    software_version: str
    outputs: dict[str, str]
    cameras: list[CameraSummary]
    messages_read: int = 0
    messages_written: int = 0
    truncated: bool = False
    damage: list[str] = field(default_factory=list)
    tracker: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> str:
        """The summary as indented JSON."""
        return json.dumps(asdict(self), indent=2, sort_keys=False)


@dataclass
class _Frame:
    index: int
    log_time: int
    stamp_ns: int
    frame_id: str
    img: ImageMessage
    boxes: NDArray[np.float64] = field(default_factory=lambda: _EMPTY_BOXES)
    scores: NDArray[np.float64] = field(default_factory=lambda: _EMPTY_SCORES)
    class_ids: list[str] = field(default_factory=list)


def _decode_timed(img: ImageMessage, work_width: int) -> tuple[DecodedFrame | None, str, float]:
    """Decode on a worker: (frame or None, the reason it failed, seconds spent)."""
    t0 = time.perf_counter()
    try:
        return _decode_for_tracking(img, work_width), "", time.perf_counter() - t0
    except (FrameError, EncodingError) as err:
        return None, str(err), time.perf_counter() - t0


def _decode_for_tracking(img: ImageMessage, work_width: int) -> DecodedFrame:
    reduce = 1
    if img.compressed:
        size = jpeg_size(img.data if isinstance(img.data, bytes) else bytes(img.data[:65536]))
        if size is not None:
            reduce = reduction_for(size[0], work_width)
    return decode_image(img, grey=True, reduce=reduce)


class _Camera:
    """One image topic's state: pairing with detections, its tracker and its outputs."""

    def __init__(self, info: TopicInfo, opts: ProcessOptions, source: str) -> None:
        self.info = info
        self.tracker = AgriSORT(opts.config)
        self.work_width = opts.config.cmc_work_width if opts.fast_decode else 0
        self.max_pending = opts.max_pending
        self.max_pending_bytes = opts.max_pending_bytes
        self.pending_bytes = 0
        self.summary = CameraSummary(
            image_topic=info.topic,
            msgtype=info.msgtype,
            detections_source=source,
            annotations_topic=f"{info.topic.rstrip('/')}/agrisort/annotations",
            tracks_topic=f"{info.topic.rstrip('/')}/agrisort/tracks",
        )
        self.pending: deque[_Frame] = deque()
        self.dets: dict[int, tuple[NDArray[np.float64], NDArray[np.float64], list[str]]] = {}
        self.latest_det_stamp = -1
        self.file_dets: dict[int, FrameDetections] | None = None
        self.wait_for_topic = source.startswith("topic ")
        self.frames: dict[int, tuple[int, int]] = {}  # tracker update index -> (frame index, stamp)
        self.ann_id = -1
        self.trk_id = -1

    def on_image(self, msg: RawMessage, img: ImageMessage) -> None:
        stamp = img.stamp_ns or msg.log_time
        frame = _Frame(self.summary.frames_read, msg.log_time, stamp, img.frame_id, img)
        self.summary.frames_read += 1
        if self.file_dets is not None:
            fd = self.file_dets.get(frame.index + 1)
            if fd is not None:
                frame.boxes = fd.boxes  # already [x1, y1, x2, y2]
                frame.scores = fd.scores
                frame.class_ids = ["grape"] * len(fd.scores)
        self.pending.append(frame)
        self.pending_bytes += len(img.data)

    def skip(self, path: Path, index: int, log_time: int, reason: str, stamp_ns: int | None = None) -> None:
        """Count a frame that cannot be used, name it in the summary and warn."""
        self.summary.frames_skipped += 1
        entry: dict[str, Any] = {"frame_index": index}
        if stamp_ns is not None:
            entry["stamp_ns"] = stamp_ns
        entry.update(log_time=log_time, reason=reason)
        self.summary.skipped.append(entry)
        log.warning("%s: %s frame %d skipped: %s", path, self.info.topic, index, reason)

    def on_detections(
        self, stamp_ns: int, boxes: NDArray[np.float64], scores: NDArray[np.float64], cls: list[str]
    ) -> None:
        self.dets[stamp_ns] = (boxes, scores, cls)
        self.latest_det_stamp = max(self.latest_det_stamp, stamp_ns)
        while len(self.dets) > 4 * self.max_pending:  # stamps that match no image: keep the newest
            del self.dets[min(self.dets)]

    def ready(self, final: bool) -> list[_Frame]:
        """Frames whose detections are settled, in order."""
        out = []
        while self.pending:
            f = self.pending[0]
            if self.wait_for_topic:
                hit = self.dets.pop(f.stamp_ns, None)
                if hit is not None:
                    f.boxes, f.scores, f.class_ids = hit
                elif not (
                    final
                    or self.latest_det_stamp > f.stamp_ns
                    or len(self.pending) > self.max_pending
                    or self.pending_bytes > self.max_pending_bytes
                ):
                    break
                else:
                    self.summary.frames_without_detections += 1
            out.append(self.pending.popleft())
            self.pending_bytes -= len(f.img.data)
        if out and self.dets:
            last = out[-1].stamp_ns
            for s in [s for s in self.dets if s <= last]:
                del self.dets[s]
        return out


class _Run:
    def __init__(self, rec: Recording, opts: ProcessOptions, out_dir: Path) -> None:
        self.rec = rec
        self.opts = opts
        self.out_dir = out_dir
        self.decoder = MessageDecoder(rec.ros_version)
        self.store = make_typestore(rec.ros_version)
        self.stem = recording_stem(rec.path)
        self.timings = {
            "read_copy": 0.0,
            "deserialise": 0.0,
            "decode": 0.0,
            "decode_wait": 0.0,
            "track": 0.0,
            "write": 0.0,
        }

    def _writer(self) -> AnnotatedWriter:
        if self.rec.kind == "ros1":
            return BagWriter(self.out_dir / "annotated.bag")
        compression = "zstd"
        files = getattr(self.rec, "_files", None)
        if files and files[0].chunk_indexes:
            compression = files[0].chunk_indexes[0].compression
        profile = "ros1" if self.rec.ros_version == 1 else "ros2"
        return McapWriter(self.out_dir / "annotated.mcap", profile=profile, compression=compression)

    def run(self) -> ProcessSummary:
        t_start = time.perf_counter()
        rec, opts = self.rec, self.opts
        cams_info = pick_cameras(rec, self.decoder, opts.image_topics)
        det_topics = detection_topics(rec, cams_info, opts.detections_topics, opts.detections_files)
        cams: dict[int, _Camera] = {}
        by_det: dict[int, list[_Camera]] = {}
        files = dict(opts.detections_files)
        if "" in files:
            files[cams_info[0].topic] = files.pop("")
        for info in cams_info:
            if info.topic in det_topics:
                det = det_topics[info.topic]
                cam = _Camera(info, opts, f"topic {det.topic}")
                ids = [t.id for t in rec.topics.values() if t.topic == det.topic]
                for i in ids:
                    by_det.setdefault(i, []).append(cam)
            else:
                path = files[info.topic]
                cam = _Camera(info, opts, f"file {path}")
                cam.file_dets = read_detections(path)
            for t in rec.topics.values():
                if t.topic == info.topic and t.msgtype in IMAGE_TYPES:
                    cams[t.id] = cam
        cameras = list(dict.fromkeys(cams.values()))

        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(
                f"{self.out_dir}: cannot create the output folder ({err.strerror}); choose another --out"
            ) from err
        writer = self._writer()
        tracks_tab = TableWriter(self.out_dir / "tracks.parquet", TRACKS_SCHEMA)
        dets_tab = TableWriter(self.out_dir / "detections.parquet", DETECTIONS_SCHEMA)
        outputs: list[AnnotatedWriter | TableWriter] = [writer, tracks_tab, dets_tab]
        try:
            for info in rec.topics.values():
                writer.add_input_topic(info, self.decoder.store)
            for cam in cameras:
                cam.ann_id = writer.add_output_topic(
                    cam.summary.annotations_topic, ANNOTATIONS_TYPE, self.store
                )
                cam.trk_id = writer.add_output_topic(cam.summary.tracks_topic, DETECTIONS_TYPE, self.store)
            for name, data in rec.metadata():
                writer.add_metadata(name, data)
            for att in rec.attachments():
                writer.add_attachment(att)
            summary = self._loop(writer, cams, by_det, cameras, tracks_tab, dets_tab)
            t0 = time.perf_counter()
            for o in outputs:
                o.commit()
            self.timings["write"] += time.perf_counter() - t0
        except BaseException:
            for o in outputs:
                o.abort()
            raise
        summary.messages_written = writer.messages
        summary.timings_s = {k: round(v, 3) for k, v in self.timings.items()}
        summary.timings_s["total"] = round(time.perf_counter() - t_start, 3)
        frames = sum(c.summary.frames_decoded for c in cameras)
        summary.timings_s["frames_per_s"] = round(frames / max(summary.timings_s["total"], 1e-9), 1)
        _write_json(self.out_dir / "summary.json", summary.to_json())
        return summary

    def _loop(
        self,
        writer: AnnotatedWriter,
        cams: dict[int, _Camera],
        by_det: dict[int, list[_Camera]],
        cameras: list[_Camera],
        tracks_tab: TableWriter,
        dets_tab: TableWriter,
    ) -> ProcessSummary:
        rec, opts, tm = self.rec, self.opts, self.timings
        pool = ThreadPoolExecutor(max_workers=opts.decode_workers) if opts.decode_workers > 0 else None
        inflight: deque[tuple[_Camera, _Frame, Future[tuple[DecodedFrame | None, str, float]] | None]] = (
            deque()
        )
        depth = max(1, opts.decode_workers) + 1
        n_read = 0
        bar = _progress(opts.progress, sum(t.count or 0 for t in rec.topics.values()), self.stem)

        def finish_one() -> None:
            cam, frame, fut = inflight.popleft()
            t0 = time.perf_counter()
            decoded, why, spent = (
                fut.result() if fut is not None else _decode_timed(frame.img, cam.work_width)
            )
            tm["decode"] += spent
            tm["decode_wait"] += time.perf_counter() - t0
            if decoded is None:
                cam.skip(rec.path, frame.index, frame.log_time, why, frame.stamp_ns)
                return
            self._track(cam, frame, decoded, writer, tracks_tab, dets_tab)

        def bad_detections(info: TopicInfo, err: Exception) -> None:
            log.warning("%s: a detections message on %s skipped: %s", rec.path, info.topic, err)

        def submit(cam: _Camera, frames: list[_Frame]) -> None:
            for f in frames:
                fut = pool.submit(_decode_timed, f.img, cam.work_width) if pool is not None else None
                inflight.append((cam, f, fut))
                while len(inflight) > depth:
                    finish_one()

        try:
            t_read = time.perf_counter()
            for msg in rec.messages():
                n_read += 1
                writer.copy(msg)
                cam = cams.get(msg.topic_id)
                det_cams = by_det.get(msg.topic_id)
                if cam is not None or det_cams is not None:
                    info = rec.topics[msg.topic_id]
                    t0 = time.perf_counter()
                    tm["read_copy"] += t0 - t_read
                    try:
                        obj = self.decoder.decode(info, msg.data)
                        if cam is not None:
                            img = image_message(info.msgtype, obj, encoding=info.encoding)
                    except (MessageError, FrameError) as err:
                        obj = None
                        if cam is not None:
                            cam.summary.frames_read += 1
                            cam.skip(rec.path, cam.summary.frames_read - 1, msg.log_time, str(err))
                        else:
                            bad_detections(info, err)
                    tm["deserialise"] += time.perf_counter() - t0
                    if obj is not None and cam is not None:
                        cam.on_image(msg, img)
                        submit(cam, cam.ready(final=False))
                    elif obj is not None and det_cams is not None:
                        try:
                            d = decode_detections(obj)
                        except MessageError as err:
                            bad_detections(info, err)
                        else:
                            for c in det_cams:
                                c.on_detections(d.stamp_ns or msg.log_time, d.boxes, d.scores, d.class_ids)
                                submit(c, c.ready(final=False))
                    t_read = time.perf_counter()
                if bar is not None:
                    bar.update(1)
            tm["read_copy"] += time.perf_counter() - t_read
            for cam in cameras:
                submit(cam, cam.ready(final=True))
            while inflight:
                finish_one()
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            if bar is not None:
                bar.close()
        for cam in cameras:
            cam.summary.tracks = cam.tracker.track_count
            cam.summary.motion_failures = cam.tracker.motion_failures
        cfg = asdict(opts.config)
        return ProcessSummary(
            recording=str(rec.path),
            kind=rec.kind,
            software_version=__version__,
            outputs={
                "annotated": str(writer.path),
                "tracks": str(tracks_tab.path),
                "detections": str(dets_tab.path),
                "summary": str(self.out_dir / "summary.json"),
            },
            cameras=[c.summary for c in cameras],
            messages_read=n_read,
            truncated=rec.truncated,
            damage=[d.reason for d in rec.damage],
            tracker=cfg,
        )

    def _track(
        self,
        cam: _Camera,
        frame: _Frame,
        decoded: DecodedFrame,
        writer: AnnotatedWriter,
        tracks_tab: TableWriter,
        dets_tab: TableWriter,
    ) -> None:
        tm = self.timings
        t0 = time.perf_counter()
        s = cam.summary
        s.width, s.height = decoded.width, decoded.height
        cam.frames[cam.tracker.frame_count] = (frame.index, frame.stamp_ns)
        tracks = cam.tracker.update(
            frame.boxes,
            frame.scores,
            decoded.image,
            timestamp=frame.stamp_ns * 1e-9,
            image_size=(decoded.width, decoded.height),
        )
        s.frames_decoded += 1
        s.detections += len(frame.scores)
        t1 = time.perf_counter()
        tm["track"] += t1 - t0
        ids = tracks.ids
        writer.write(
            cam.ann_id,
            frame.log_time,
            encode_annotations(
                self.store,
                self.rec.ros_version,
                frame.stamp_ns,
                tracks.boxes,
                ids,
                tracks.coasting,
                tracks.scores,
            ),
        )
        writer.write(
            cam.trk_id,
            frame.log_time,
            encode_detections(
                self.store,
                self.rec.ros_version,
                frame.stamp_ns,
                frame.frame_id,
                tracks.boxes,
                np.where(tracks.coasting, 0.0, tracks.scores),
                ids=[str(int(i)) for i in ids],
            ),
        )
        self._rows(cam, frame, tracks, tracks_tab, dets_tab)
        while len(cam.frames) > 4096:
            del cam.frames[next(iter(cam.frames))]
        tm["write"] += time.perf_counter() - t1

    def _rows(
        self, cam: _Camera, frame: _Frame, tracks: Tracks, tracks_tab: TableWriter, dets_tab: TableWriter
    ) -> None:
        n = len(tracks)
        b = tracks.boxes
        fi = [frame.index] * n
        st = [frame.stamp_ns] * n
        ids = tracks.ids.tolist()
        xs, ys = b[:, 0].tolist(), b[:, 1].tolist()
        ws, hs = (b[:, 2] - b[:, 0]).tolist(), (b[:, 3] - b[:, 1]).tolist()
        sc = np.where(tracks.coasting, 0.0, tracks.scores).tolist()
        state = ["coasting" if c else "matched" for c in tracks.coasting.tolist()]
        for bf in tracks.backfill:
            where = cam.frames.get(bf.frame_index)
            if where is None:
                continue
            fi.append(where[0])
            st.append(where[1])
            ids.append(bf.track_id)
            xs.append(float(bf.box[0]))
            ys.append(float(bf.box[1]))
            ws.append(float(bf.box[2] - bf.box[0]))
            hs.append(float(bf.box[3] - bf.box[1]))
            sc.append(bf.score)
            state.append("matched")
        m = len(ids)
        tracks_tab.append(
            recording=[self.stem] * m,
            image_topic=[cam.info.topic] * m,
            frame_index=fi,
            stamp_ns=st,
            track_id=ids,
            x=xs,
            y=ys,
            w=ws,
            h=hs,
            score=sc,
            state=state,
        )
        cam.summary.track_rows += m
        k = len(frame.scores)
        if k:
            d = frame.boxes
            dets_tab.append(
                recording=[self.stem] * k,
                image_topic=[cam.info.topic] * k,
                frame_index=[frame.index] * k,
                stamp_ns=[frame.stamp_ns] * k,
                x=d[:, 0].tolist(),
                y=d[:, 1].tolist(),
                w=(d[:, 2] - d[:, 0]).tolist(),
                h=(d[:, 3] - d[:, 1]).tolist(),
                score=frame.scores.tolist(),
                class_id=list(frame.class_ids) if len(frame.class_ids) == k else ["grape"] * k,
            )


def _progress(enabled: bool, total: int, name: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total or None, unit="msg", desc=name, leave=False)


def _write_json(path: Path, text: str) -> None:
    tmp = temp_beside(path)
    try:
        with tmp.open("w", encoding="utf-8") as fh:
            fh.write(text + "\n")
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write ({err.strerror})") from err


def process_recording(
    path: str | Path,
    out: str | Path,
    options: ProcessOptions | None = None,
    *,
    on_open: Callable[[Recording], None] | None = None,
) -> ProcessSummary:
    """Track every chosen camera of a recording and write the outputs under ``out/<recording stem>/``.

    Args:
        path: MCAP file, ROS 2 bag folder or ROS 1 bag.
        out: Output folder; the recording's outputs go into a sub-folder named after it.
        options: What to process and how.
        on_open: Called with the open recording before processing (the CLI reports on it).

    Returns:
        The summary (also written as summary.json).

    Raises:
        RecordingError: The recording cannot be read.
        TopicError: A topic asked for is missing, or no camera can be chosen.
        EncodingError: A chosen topic's encoding cannot be decoded.
        UsageError: The options do not fit the recording.
        OutputError: An output cannot be written.
    """
    opts = options or ProcessOptions()
    with open_recording(path) as rec:
        if on_open is not None:
            on_open(rec)
        out_dir = Path(out) / recording_stem(rec.path)
        summary = _Run(rec, opts, out_dir).run()
    if summary.truncated:
        log.warning(
            "%s: the recording is cut off or damaged (%s); read up to the last intact message",
            path,
            "; ".join(summary.damage),
        )
    return summary
