"""One camera of a ``process`` run: its detection source, its tracker, its output topics and counters."""

from __future__ import annotations

import logging
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from agrisort_logs.count import HeldTracks
from agrisort_logs.detect import (
    DetectionSource,
    FileDetections,
    Frame,
    ModelDetections,
    TopicDetections,
    valid_detections,
)
from agrisort_logs.pipeline.keyframes import SpooledKeyframes
from agrisort_logs.recording import MessageDecoder, RawMessage, Recording, TopicInfo
from agrisort_logs.recording.images import IMAGE_TYPES, DecodedFrame, ImageMessage
from agrisort_logs.recording.topics import detection_topics, pick_cameras
from agrisort_logs.write.outputs import CameraTopics
from agrisort_logs.write.summary import CameraSummary
from tracker import AgriSORT, Alignment, CameraMotion, RowFrame, StitchResult, TrackerConfig, Tracks

__all__ = ["CameraRun", "Cameras"]

log = logging.getLogger(__name__)

_EARLIER_FRAMES = 4096
"""Tracker frames whose (frame index, stamp) are kept for backfilled boxes."""
_WARNED_FRAMES = 5
"""Skipped frames of one camera named on stderr; the rest are listed in summary.json only."""


class CameraRun:
    """One image topic's state through a run.

    Args:
        info: The image topic.
        source: Where its frames get their detections.
        config: Tracker settings.
        work_width: Width JPEGs may be decoded down to (0: full size).
    """

    def __init__(
        self, info: TopicInfo, source: DetectionSource, config: TrackerConfig, work_width: int
    ) -> None:
        self.info = info
        self.source = source
        self.tracker = AgriSORT(config)
        self.work_width = work_width
        self.topics = CameraTopics(info.topic)
        self.summary = CameraSummary(
            image_topic=info.topic,
            msgtype=info.msgtype,
            detections_source=source.description,
            annotations_topic=self.topics.annotations,
            tracks_topic=self.topics.tracks,
            track_count_topic=self.topics.track_count,
        )
        self.earlier: dict[int, tuple[int, int]] = {}  # tracker frame index -> (frame index, stamp)
        self.row = RowFrame()  # every tracked frame's transform to the row frame
        self.held: HeldTracks | None = None  # the tracks held for the offline stitching pass
        self.colour = False  # decode in colour at full size (a model detects on it)
        self.stitched: StitchResult | None = None
        self.alignment: Alignment | None = None  # the row frame's global alignment (loop closures)
        self.keyframes: SpooledKeyframes | None = None  # loop closing's keyframes, in a spool file
        # the camera motion of frames estimated ahead (decoding workers), by frame index, until tracked;
        # a frame without one is estimated by the tracker itself
        self.ahead: dict[int, CameraMotion] = {}

    def spool_keyframes(self, path: Path) -> None:
        """Keep loop closing's keyframes in a spool file at ``path`` (before the first frame)."""
        if self.tracker.loops is not None and self.keyframes is None:
            self.keyframes = SpooledKeyframes(path)
            self.tracker.loops.use_store(self.keyframes)

    def close_keyframes(self) -> None:
        """Remove the keyframes' spool file (after the last frame; the tracker keeps no keyframes then)."""
        if self.keyframes is not None:
            if self.tracker.loops is not None:
                self.tracker.loops.release_keyframes()
            self.keyframes.close()
            self.keyframes = None

    def on_image(self, msg: RawMessage, img: ImageMessage) -> None:
        """Take a new image message; it waits in the detection source."""
        frame = Frame(self.summary.frames_read, msg.log_time, img.stamp_ns or msg.log_time, img.frame_id, img)
        self.summary.frames_read += 1
        self.source.push_frame(frame)

    def skip(self, path: Path, index: int, log_time: int, reason: str, stamp_ns: int | None = None) -> None:
        """Count a frame that cannot be used, name it in the summary and warn."""
        self.summary.frames_skipped += 1
        entry: dict[str, Any] = {"frame_index": index}
        if stamp_ns is not None:
            entry["stamp_ns"] = stamp_ns
        entry.update(log_time=log_time, reason=reason)
        self.summary.skipped.append(entry)
        n = self.summary.frames_skipped
        if n <= _WARNED_FRAMES:
            more = (
                "; further skipped frames of this topic are not named here (summary.json lists every one "
                "under cameras[].skipped)"
                if n == _WARNED_FRAMES
                else ""
            )
            log.warning("%s: %s frame %d skipped: %s%s", path, self.info.topic, index, reason, more)

    def track(self, path: Path, frame: Frame, decoded: DecodedFrame) -> Tracks:
        """Track one decoded frame with its detections (bad ones dropped, counted and warned about)."""
        s = self.summary
        s.width, s.height = decoded.width, decoded.height
        self.earlier[self.tracker.frame_count] = (frame.index, frame.stamp_ns)
        d, dropped = valid_detections(frame.detections, decoded.width, decoded.height)
        if dropped:
            frame.detections = d
            self._dropped(path, frame, dropped)
        tracks = self.tracker.update(
            d.boxes,
            d.scores,
            decoded.image,
            timestamp=frame.stamp_ns * 1e-9,
            image_size=(decoded.width, decoded.height),
            estimated=self.ahead.pop(frame.index, None),
        )
        s.frames_decoded += 1
        s.detections += len(d.scores)
        self.row.add(tracks.motion.matrix, (decoded.width, decoded.height))
        return tracks

    def _dropped(self, path: Path, frame: Frame, dropped: dict[str, int]) -> None:
        for reason, n in dropped.items():
            if reason not in self.summary.detections_dropped:
                log.warning(
                    "%s: %s: detections dropped (%s), first in frame %d stamped %d from %s; "
                    "the rest of the frame and the recording are kept",
                    path,
                    self.info.topic,
                    reason,
                    frame.index,
                    frame.stamp_ns,
                    self.source.description,
                )
            self.summary.detections_dropped[reason] = self.summary.detections_dropped.get(reason, 0) + n

    def forget_old_frames(self) -> None:
        """Bound the frames kept for backfilled boxes."""
        while len(self.earlier) > _EARLIER_FRAMES:
            del self.earlier[next(iter(self.earlier))]

    def end(self) -> None:
        """End the camera's tracking: the tracks the end of the recording confirms go to the held tracks.

        They are those it cut short (:meth:`tracker.AgriSORT.finish`), placed into their own frames (the
        last few, all held) by the replay; call it before the stitching. Without held tracks there is no
        backfill, so the tracker has no boxes to give at the end.
        """
        if self.held is not None:
            self.held.end(self.tracker.finish())

    def release_row(self) -> None:
        """Let the row frame go once the held frames are written (88 bytes a frame).

        The alignment keeps only what the summary reports.
        """
        self.row = RowFrame()  # the held tracks let theirs go when closed
        if self.alignment is not None:
            self.alignment = replace(self.alignment, poses=np.zeros((0, 3, 3)))

    def finish(self, path: Path) -> CameraSummary:
        """The camera's summary, with the tracker's and the source's counts; warns about the pairing."""
        s = self.summary
        s.tracks = s.tracks_before_stitching = self.tracker.track_count
        if self.stitched is not None:
            s.tracks -= len(self.stitched.merges)
            s.merges = [asdict(m) for m in self.stitched.merges]
        s.motion_failures = self.tracker.motion_failures
        if self.tracker.loops is not None:
            st = self.tracker.loops.stats
            s.loop_closures = {
                "keyframes": st.keyframes,
                "proposed": st.proposed,
                "accepted": st.accepted,
                "rejected": st.rejected,
                "dropped_by_alignment": len(self.alignment.dropped) if self.alignment else 0,
                "seconds": round(st.seconds + (self.alignment.seconds if self.alignment else 0.0), 4),
            }
        s.frames_without_detections = self.source.frames_without_detections
        for reason, n in self.source.dropped.items():
            s.detections_dropped[reason] = s.detections_dropped.get(reason, 0) + n
        s.pairing = self.source.pairing()
        for warning in self.source.finish(s.frames_read):
            log.warning("%s: %s: %s", path, self.info.topic, warning)
        return s


class Cameras:
    """The cameras of a run, found by the recording's topic ids.

    Args:
        rec: The open recording.
        decoder: Its message decoder (to read the image topics' first messages).
        image_topics: Cameras asked for (empty: the only colour image topic).
        detections_topics: Detection2DArray topic per image topic ("" means the only camera).
        detections_files: MOT det.txt per image topic ("" means the only camera).
        config: Tracker settings.
        work_width: Width JPEGs may be decoded down to (0: full size).
        max_pending: Frames of one camera held while waiting for their detections.
        max_pending_bytes: Bytes of image data of one camera held while waiting.
        tolerance_ns: Largest stamp difference between an image and its detections message.
        model: What the detector run on every camera is (``process --model``); None: detections come
            from the recording or det.txt files.

    Raises:
        TopicError: A topic asked for is missing, or no camera can be chosen.
        EncodingError: A chosen topic's encoding cannot be decoded.
        UsageError: The options do not fit the recording.
        DetectionFileError: A det.txt cannot be read.
    """

    def __init__(
        self,
        rec: Recording,
        decoder: MessageDecoder,
        image_topics: list[str],
        detections_topics: dict[str, str],
        detections_files: dict[str, Path],
        config: TrackerConfig,
        work_width: int,
        max_pending: int,
        max_pending_bytes: int,
        tolerance_ns: int,
        model: str | None = None,
    ) -> None:
        infos = pick_cameras(rec, decoder, image_topics)
        det_topics = (
            {} if model is not None else detection_topics(rec, infos, detections_topics, detections_files)
        )
        files = dict(detections_files)
        if "" in files:
            files[infos[0].topic] = files.pop("")
        self.by_image: dict[int, CameraRun] = {}
        self.by_detections: dict[int, list[CameraRun]] = {}
        for info in infos:
            source: DetectionSource
            if model is not None:
                source = ModelDetections(model)
            elif info.topic in det_topics:
                det = det_topics[info.topic]
                ids = frozenset(t.id for t in rec.topics.values() if t.topic == det.topic)
                source = TopicDetections(det.topic, ids, tolerance_ns, max_pending, max_pending_bytes)
            else:
                source = FileDetections(files[info.topic], max_pending, max_pending_bytes)
            cam = CameraRun(info, source, config, 0 if model is not None else work_width)
            cam.colour = model is not None  # the detector needs the full colour image
            for i in sorted(source.topic_ids):
                self.by_detections.setdefault(i, []).append(cam)
            for t in rec.topics.values():
                if t.topic == info.topic and t.msgtype in IMAGE_TYPES:
                    self.by_image[t.id] = cam
        self.all = list(dict.fromkeys(self.by_image.values()))
