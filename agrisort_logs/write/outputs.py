"""The outputs of one ``process`` run: the annotated recording and the Parquet tables, written together.

Every input message is copied as it is read; each tracked frame adds an ImageAnnotations and a
Detection2DArray message on the camera's ``<image topic>/agrisort/...`` topics, logged at the image's log
time, and rows of the tables. Nothing appears under its final name before :meth:`RunOutputs.commit`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import OutputError
from agrisort_logs.recording import Recording, recording_stem
from agrisort_logs.rosmsgs import ANNOTATIONS_TYPE, DETECTIONS_TYPE, encode_annotations, encode_detections
from agrisort_logs.write.annotated import AnnotatedWriter, BagWriter, McapWriter
from agrisort_logs.write.tables import TrackTables
from tracker import Tracks

__all__ = ["CameraTopics", "RunOutputs"]


class CameraTopics:
    """The two output topics of one camera and their writer ids.

    Args:
        image_topic: The camera's image topic.
    """

    def __init__(self, image_topic: str) -> None:
        base = image_topic.rstrip("/")
        self.image_topic = image_topic
        self.annotations = f"{base}/agrisort/annotations"
        self.tracks = f"{base}/agrisort/tracks"
        self.annotations_id = -1
        self.tracks_id = -1


def _annotated_writer(rec: Recording, out_dir: Path) -> AnnotatedWriter:
    """``annotated.bag`` for a ROS 1 bag; otherwise ``annotated.mcap`` with the input's chunk compression."""
    if rec.kind == "ros1":
        return BagWriter(out_dir / "annotated.bag")
    compression = rec.chunk_compression
    profile = "ros1" if rec.ros_version == 1 else "ros2"
    return McapWriter(
        out_dir / "annotated.mcap",
        profile=profile,
        compression="zstd" if compression is None else compression,
    )


class RunOutputs:
    """The annotated copy of a recording plus ``tracks``, ``detections`` and ``motion.parquet``.

    Args:
        rec: The open recording.
        out_dir: The recording's output folder (created).
        store: The run's type store (input definitions and the output types).

    Raises:
        OutputError: The folder or a file cannot be created.
    """

    def __init__(self, rec: Recording, out_dir: Path, store: Typestore) -> None:
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(
                f"{out_dir}: cannot create the output folder ({err.strerror}); choose another --out"
            ) from err
        self.rec = rec
        self.out_dir = out_dir
        self.store = store
        self.writer = _annotated_writer(rec, out_dir)
        try:
            self.tables = TrackTables(out_dir, recording_stem(rec.path))
        except BaseException:
            self.writer.abort()
            raise

    @property
    def paths(self) -> dict[str, str]:
        """Each output's final path, by name."""
        t = self.tables
        return {
            "annotated": str(self.writer.path),
            "tracks": str(t.tracks.path),
            "detections": str(t.detections.path),
            "motion": str(t.motion.path),
            "summary": str(self.out_dir / "summary.json"),
        }

    def start(self, cameras: list[CameraTopics]) -> None:
        """Register every input topic, each camera's output topics, and copy metadata and attachments."""
        w = self.writer
        for info in self.rec.topics.values():
            w.add_input_topic(info, self.store)
        for cam in cameras:
            cam.annotations_id = w.add_output_topic(cam.annotations, ANNOTATIONS_TYPE, self.store)
            cam.tracks_id = w.add_output_topic(cam.tracks, DETECTIONS_TYPE, self.store)
        for name, data in self.rec.metadata():
            w.add_metadata(name, data)
        for att in self.rec.attachments():
            w.add_attachment(att)

    def add_frame(
        self,
        cam: CameraTopics,
        log_time: int,
        stamp_ns: int,
        frame_id: str,
        tracks: Tracks,
    ) -> None:
        """Write one frame's tracks as an ImageAnnotations and a Detection2DArray message."""
        version = self.rec.ros_version
        ids = tracks.ids
        self.writer.write(
            cam.annotations_id,
            log_time,
            encode_annotations(
                self.store, version, stamp_ns, tracks.boxes, ids, tracks.coasting, tracks.scores
            ),
        )
        self.writer.write(
            cam.tracks_id,
            log_time,
            encode_detections(
                self.store,
                version,
                stamp_ns,
                frame_id,
                tracks.boxes,
                np.where(tracks.coasting, 0.0, tracks.scores),
                ids=[str(int(i)) for i in ids],
            ),
        )

    def commit(self) -> None:
        """Move every file to its final name.

        Raises:
            OutputError: A file cannot be finished.
        """
        self.writer.commit()
        self.tables.commit()

    def abort(self) -> None:
        """Drop every partial file."""
        self.writer.abort()
        self.tables.abort()
