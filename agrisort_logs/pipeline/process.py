"""``agrisort-logs process``: a recording in; annotated recording, Parquet tables and a summary out.

One pass over the recording in log-time order, through the stages: the reader (:mod:`agrisort_logs.recording`)
yields raw messages; every message is copied to the outputs (:mod:`agrisort_logs.write`); each camera's
images wait in its detection source (:mod:`agrisort_logs.detect`) until their detections are settled, are
decoded on a worker thread (:mod:`agrisort_logs.pipeline.workers`) and tracked by the camera's own
:class:`tracker.AgriSORT`; the tracks go out as messages and table rows.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agrisort_logs import __version__
from agrisort_logs.count import CountedBoxes, HeldFrame, HeldTracks, Intrinsics, count_walk, write_table
from agrisort_logs.count.sightings import CAMERA_SIDES, CameraSide
from agrisort_logs.detect import DEFAULT_TOLERANCE_NS, Detections, Frame, ModelOptions
from agrisort_logs.errors import FrameError, MessageError, OutputError
from agrisort_logs.pipeline.camera import CameraRun, Cameras
from agrisort_logs.pipeline.detecting import ModelStage, open_model
from agrisort_logs.pipeline.memory import release_freed_memory
from agrisort_logs.pipeline.sensors import RowOptions, Sensors
from agrisort_logs.pipeline.workers import DecodeQueue
from agrisort_logs.recording import MessageDecoder, RawMessage, Recording, open_recording, recording_stem
from agrisort_logs.recording.images import DecodedFrame, image_message
from agrisort_logs.rosmsgs import make_typestore
from agrisort_logs.write import CameraSummary, ProcessSummary, RunOutputs, write_summary
from agrisort_logs.write.outputs import refuse_inside
from agrisort_logs.write.tables import TRACKS_SCHEMA
from tracker import TrackerConfig

__all__ = ["CameraSummary", "ProcessOptions", "ProcessSummary", "RowOptions", "process_recording"]

log = logging.getLogger(__name__)


@dataclass
class ProcessOptions:
    """What ``process`` does with a recording.

    Attributes:
        image_topics: Cameras to process (empty: the recording's only colour image topic).
        detections_topics: Detection2DArray topic per image topic (key "" means the only camera).
        detections_files: MOT det.txt file per image topic (key "" means the only camera).
        config: Tracker settings (its fps is used only where frames have no stamps).
        pair_tolerance_s: Largest difference between an image's header stamp and its detections message's
            (the nearest within it pairs; unstamped messages pair in order).
        max_pending: Frames of one camera held while waiting for their detections message.
        max_pending_bytes: Bytes of image data of one camera held while waiting (raw images are big).
        decode_workers: Threads that decode images (0: decode on the main thread).
        fast_decode: Decode JPEGs straight to grey at a reduced scale that still covers the camera-motion
            working width (False: full-size decode, which the estimator then shrinks).
        progress: Show a progress bar.
        rows: Which vineyard row each part of the recording belongs to, and where its depth is.
        model: A detector to run on every frame of every camera (the recording's own detections topic,
            if any, is then only copied).
    """

    image_topics: list[str] = field(default_factory=list)
    detections_topics: dict[str, str] = field(default_factory=dict)
    detections_files: dict[str, Path] = field(default_factory=dict)
    config: TrackerConfig = field(default_factory=lambda: TrackerConfig.preset("default"))
    pair_tolerance_s: float = DEFAULT_TOLERANCE_NS / 1e9
    max_pending: int = 64
    max_pending_bytes: int = 64 << 20
    decode_workers: int = 1
    fast_decode: bool = True
    progress: bool = False
    rows: RowOptions = field(default_factory=RowOptions)
    model: ModelOptions | None = None


class _Run:
    """One recording through the stages."""

    def __init__(
        self, rec: Recording, opts: ProcessOptions, out_dir: Path, name: str, name_reason: str
    ) -> None:
        self.rec, self.opts, self.out_dir = rec, opts, out_dir
        self.name, self.name_reason = name, name_reason
        self.store = make_typestore(rec.ros_version)  # the one type store: input definitions and outputs
        self.decoder = MessageDecoder(rec.ros_version, self.store)
        keys = ("read_copy", "deserialise", "decode", "decode_wait", "track", "write")
        self.timings = dict.fromkeys(keys, 0.0)
        self.n_read = 0

    def run(self) -> ProcessSummary:
        t_start = time.perf_counter()
        opts, tm = self.opts, self.timings
        work_width = opts.config.cmc_work_width if opts.fast_decode else 0
        self.detector = open_model(opts.model)
        self.cams = Cameras(
            self.rec,
            self.decoder,
            opts.image_topics,
            opts.detections_topics,
            opts.detections_files,
            opts.config,
            work_width,
            opts.max_pending,
            opts.max_pending_bytes,
            round(opts.pair_tolerance_s * 1e9),
            model=None if self.detector is None else f"model {self.detector.describe()}",
        )
        self.sensors = Sensors(self.rec, self.decoder, opts.rows, self.cams.all[0].info.topic, self.name)
        self.outputs = RunOutputs(self.rec, self.out_dir, self.store, self.name)
        try:
            save = opts.model is not None and opts.model.save_detections
            self.outputs.start([c.topics for c in self.cams.all], detections=save)
            # what counting reads of tracks.parquet, gathered as it is written (not read back)
            self.counted = CountedBoxes(TRACKS_SCHEMA)
            self.outputs.tables.tracks.keep = self.counted.add
            staging = self.outputs.staging
            for i, cam in enumerate(self.cams.all):
                if opts.config.offline_stitch or opts.config.backfill:  # held: stitched, backfills placed
                    cam.held = HeldTracks(staging / f".tracks-{i}.spool", cam.row)
                cam.spool_keyframes(staging / f".keyframes-{i}.spool")
            self._loop()
            for cam in self.cams.all:  # the forward pass is over: no more loop closures
                cam.close_keyframes()
            release_freed_memory()  # each stage's peak, not their sum (agrisort_logs/pipeline/memory.py)
            self._write_held()
            t0 = time.perf_counter()
            self.outputs.commit()
            tm["write"] += time.perf_counter() - t0
            summary = self._summary()
            release_freed_memory()
            t0 = time.perf_counter()
            self._count(summary)
            tm["count"] = time.perf_counter() - t0
            summary.timings_s = {k: round(v, 3) for k, v in tm.items()}
            summary.timings_s["total"] = round(time.perf_counter() - t_start, 3)
            frames = sum(c.frames_decoded for c in summary.cameras)
            summary.timings_s["frames_per_s"] = round(frames / max(summary.timings_s["total"], 1e-9), 1)
            write_summary(self.outputs.summary_path, summary)
            self.outputs.install()  # the whole folder appears at once
        except OSError as err:  # a full disk, a quota: anything the writers did not name
            self.outputs.abort()
            raise OutputError(
                f"{self.out_dir}: cannot write the outputs ({err.strerror or err}); "
                "free some space or choose another --out"
            ) from err
        except BaseException:
            self.outputs.abort()
            raise
        finally:
            for cam in self.cams.all:
                cam.close_keyframes()
        return summary

    def _loop(self) -> None:
        """Read every message once: copy it, route images and detections, track what is settled."""
        rec, tm = self.rec, self.timings
        queue = DecodeQueue(self.opts.decode_workers, self._decoded, tm)
        m = self.opts.model
        self.stage = (
            ModelStage(self.detector, m.batch_size, self._track, tm)
            if self.detector is not None and m is not None
            else None
        )
        bar = _progress(self.opts.progress, sum(t.count or 0 for t in rec.topics.values()), self.name)
        side = self.sensors.topic_ids
        try:
            t_read = time.perf_counter()
            for msg in rec.messages():
                self.n_read += 1
                self.outputs.writer.copy(msg)
                if msg.topic_id in side:
                    t0 = time.perf_counter()
                    tm["read_copy"] += t0 - t_read
                    self.sensors.on_message(msg)
                    t_read = time.perf_counter()
                    tm["deserialise"] += t_read - t0
                elif msg.topic_id in self.cams.by_image or msg.topic_id in self.cams.by_detections:
                    t0 = time.perf_counter()
                    tm["read_copy"] += t0 - t_read
                    self._route(msg, queue)
                    t_read = time.perf_counter()
                if bar is not None:
                    bar.update(1)
            tm["read_copy"] += time.perf_counter() - t_read
            for cam in self.cams.all:
                queue.submit(cam, cam.source.ready(final=True))
            queue.drain()
            if self.stage is not None:
                self.stage.drain()
        finally:
            queue.close()
            if self.stage is not None:
                self.stage.close()
            if bar is not None:
                bar.close()

    def _route(self, msg: RawMessage, queue: DecodeQueue) -> None:
        """An image goes to its camera's detection source; a detections message to its cameras' sources."""
        info = self.rec.topics[msg.topic_id]
        cam = self.cams.by_image.get(msg.topic_id)
        t0 = time.perf_counter()
        try:
            if cam is not None:
                img = image_message(info.msgtype, self.decoder.decode(info, msg.data), encoding=info.encoding)
            else:
                d = self.decoder.detections(info, msg.data)
        except (MessageError, FrameError) as err:
            self.timings["deserialise"] += time.perf_counter() - t0
            if cam is not None:
                cam.summary.frames_read += 1
                cam.skip(self.rec.path, cam.summary.frames_read - 1, msg.log_time, str(err))
            else:
                log.warning("%s: a detections message on %s skipped: %s", self.rec.path, info.topic, err)
            return
        self.timings["deserialise"] += time.perf_counter() - t0
        if cam is not None:
            cam.on_image(msg, img)
            queue.submit(cam, cam.source.ready(final=False))
            return
        for c in self.cams.by_detections[msg.topic_id]:
            c.source.push_detections(d.stamp_ns, Detections(d.boxes, d.scores, d.class_ids), msg.log_time)
            queue.submit(c, c.source.ready(final=False))

    def _decoded(self, cam: CameraRun, frame: Frame, decoded: DecodedFrame | None, why: str) -> None:
        """A decoded frame goes to the model (with ``--model``) or straight to tracking."""
        if decoded is not None and self.stage is not None:
            self.stage.add(cam, frame, decoded)
        else:
            self._track(cam, frame, decoded, why)

    def _track(self, cam: CameraRun, frame: Frame, decoded: DecodedFrame | None, why: str = "") -> None:
        """Track a decoded frame and write its outputs (a frame that did not decode is skipped)."""
        if decoded is None:
            cam.skip(self.rec.path, frame.index, frame.log_time, why, frame.stamp_ns)
            return
        t0 = time.perf_counter()
        tracks = cam.track(self.rec.path, frame, decoded)
        t1 = time.perf_counter()
        self.timings["track"] += t1 - t0
        d = frame.detections
        tables = self.outputs.tables
        if self.outputs.saves_detections:
            self.outputs.add_detections(cam.topics, frame.log_time, frame.stamp_ns, frame.frame_id, d)
        sizes = (
            self.sensors.sizes(frame.stamp_ns, tracks.boxes, (decoded.width, decoded.height))
            if cam is self.cams.all[0] and self.sensors.depth_topic
            else None
        )
        tables.add_detections(cam.info.topic, frame.index, frame.stamp_ns, (d.boxes, d.scores, d.class_ids))
        tables.add_motion(cam.info.topic, frame.index, frame.stamp_ns, tracks)
        if cam.held is not None:  # the ids are final only after the stitching pass: written then
            backfilled = {b.frame_index for b in tracks.backfill}
            earlier = {k: cam.earlier[k] for k in backfilled if k in cam.earlier}
            cam.held.add(
                HeldFrame(frame.index, frame.log_time, frame.stamp_ns, frame.frame_id, tracks, earlier, sizes)
            )
        else:
            self.outputs.add_frame(cam.topics, frame.log_time, frame.stamp_ns, frame.frame_id, tracks)
            cam.summary.track_rows += tables.add_tracks(
                cam.info.topic, frame.index, frame.stamp_ns, tracks, cam.earlier, cam.row, sizes
            )
        cam.forget_old_frames()
        self.timings["write"] += time.perf_counter() - t1

    def _write_held(self) -> None:
        """Stitch each camera's held tracks and write their messages and rows with the final ids."""
        for cam in self.cams.all:
            if cam.held is None:
                continue
            t0 = time.perf_counter()
            cam.end()
            if cam.tracker.closures:  # one consistent row frame for the stitching and the row positions
                cam.alignment = cam.row.align(cam.tracker.closures, self.opts.config.align_linear_prior)
                release_freed_memory()  # the solve's arrays (about 50 MB for a moment)
            cam.stitched = cam.held.stitch(self.opts.config)
            release_freed_memory()
            t1 = time.perf_counter()
            self.timings["stitch"] = self.timings.get("stitch", 0.0) + t1 - t0
            for h in cam.held.replay(cam.stitched):
                self.outputs.add_frame(cam.topics, h.log_time, h.stamp_ns, h.frame_id, h.tracks)
                cam.summary.track_rows += self.outputs.tables.add_tracks(
                    cam.info.topic, h.frame_index, h.stamp_ns, h.tracks, h.earlier, cam.row, h.sizes
                )
            cam.held.close()
            cam.release_row()
            self.timings["write"] += time.perf_counter() - t1

    def _count(self, summary: ProcessSummary) -> None:
        """The counting stage: bunches.parquet and yield.parquet from the finished tracks table."""
        tracks = self.counted.table()  # the matched boxes of tracks.parquet: about half the table
        merged: dict[str, dict[int, list[int]]] = {}
        for cam in self.cams.all:
            if cam.stitched is not None:
                into = merged.setdefault(cam.info.topic, {})
                for m in cam.stitched.merges:
                    into.setdefault(m.kept, []).append(m.merged)
        rows = self.opts.rows
        walk = count_walk(
            tracks,
            recording=self.name,
            timeline=self.sensors.timeline(),
            gnss=self.sensors.gnss(),
            row_map=self.sensors.row_map,
            gnss_tolerance_m=rows.gnss_tolerance_m,
            merged_from=merged,
            placing=self._placing(),
        )
        settings = {"recording": str(self.rec.path), "rows": rows.as_settings(), "tracker": summary.tracker}
        staging = self.outputs.staging
        write_table(walk.bunches, staging / "bunches.parquet", settings)
        write_table(walk.yield_, staging / "yield.parquet", settings)
        summary.bunches = walk.bunches.num_rows
        for r in walk.yield_.to_pylist():
            if r["row_id"] is None:
                summary.unassigned_bunches = int(r["bunches"])
            else:
                summary.rows[str(r["row_id"])] = int(r["bunches"])
        summary.sensors = self.sensors.report()
        why = self.sensors.why_unassigned() if summary.bunches else ""
        if why and summary.unassigned_bunches == summary.bunches:
            log.warning("%s: every bunch (%d) is in no row: %s", self.rec.path, summary.bunches, why)

    def _placing(self) -> tuple[str, Intrinsics, CameraSide] | None:
        """The depth camera, its intrinsics at its image size and its side, where all are known."""
        side, intr, cam = self.opts.rows.camera_side, self.sensors.intrinsics, self.cams.all[0]
        if side not in CAMERA_SIDES or intr is None or not cam.summary.width:
            return None
        size = (cam.summary.width, cam.summary.height)
        placed = intr if (intr.width, intr.height) == size else intr.scaled(*size)
        return cam.info.topic, placed, "left" if side == "left" else "right"

    def _summary(self) -> ProcessSummary:
        rec = self.rec
        return ProcessSummary(
            recording=str(rec.path),
            kind=rec.kind,
            software_version=__version__,
            outputs=self.outputs.paths,
            cameras=[c.finish(rec.path) for c in self.cams.all],
            messages_read=self.n_read,
            messages_written=self.outputs.writer.messages,
            truncated=rec.truncated,
            damage=[d.reason for d in rec.damage],
            tracker=asdict(self.opts.config),
            output_name=self.name,
            output_name_reason=self.name_reason,
            detector={} if self.detector is None else self.detector.summary(),
        )


def _progress(enabled: bool, total: int, name: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total or None, unit="msg", desc=name, leave=False)


def process_recording(
    path: str | Path,
    out: str | Path,
    options: ProcessOptions | None = None,
    *,
    name: str | None = None,
    name_reason: str = "",
) -> ProcessSummary:
    """Track every chosen camera of a recording and write the outputs under ``out/<name>/``.

    The folder appears whole once everything is written; a failed or interrupted run leaves none (and
    an earlier run's folder of the same name as it was).

    Args:
        path: MCAP file, ROS 2 bag folder or ROS 1 bag.
        out: Output folder; the recording's outputs go into a sub-folder named after it.
        options: What to process and how.
        name: The sub-folder's name and the tables' ``recording`` value (default: the stem of the
            resolved path; see :func:`agrisort_logs.pipeline.naming.output_names` for several recordings).
        name_reason: How ``name`` was made unique, for the summary.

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
        name = name or recording_stem(Path(rec.path).resolve()) or "recording"
        out_dir = Path(out) / name
        refuse_inside(rec, out_dir)
        summary = _Run(rec, opts, out_dir, name, name_reason).run()
    if summary.truncated:
        log.warning(
            "%s: the recording is cut off or damaged (%s); read up to the last intact message",
            path,
            "; ".join(summary.damage),
        )
    return summary
