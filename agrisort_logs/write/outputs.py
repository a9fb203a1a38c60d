"""The outputs of one ``process`` run: the annotated recording, the Parquet tables and the summary, as a set.

Every input message is copied as it is read; each tracked frame adds an ImageAnnotations, a
Detection2DArray and a UInt32 (its number of tracks) message on the camera's ``<image topic>/agrisort/...``
topics, logged at the image's log time, and rows of the tables; ``foxglove-layout.json`` shows those topics
in Foxglove. The files are written into a hidden staging folder beside the recording's
output folder (``OUT/.<name>.<pid>.<random>.tmp``), which :meth:`RunOutputs.install` renames to
``OUT/<name>`` once every file is complete: the folder appears whole, or not at all. A run killed
before that leaves only its staging folder, which the next run into the same ``OUT`` removes.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
from rosbags.typesys.store import Typestore

from agrisort_logs.detect.base import Detections
from agrisort_logs.errors import OutputError, UsageError
from agrisort_logs.files import make_temp_folder
from agrisort_logs.recording import Recording, recording_stem
from agrisort_logs.rosmsgs import (
    ANNOTATIONS_TYPE,
    DETECTIONS_TYPE,
    TRACK_COUNT_TYPE,
    encode_annotations,
    encode_detections,
    encode_track_count,
)
from agrisort_logs.rosmsgs.cdrwrite import fits
from agrisort_logs.write.annotated import AnnotatedWriter, BagWriter, McapWriter
from agrisort_logs.write.foxglove import LAYOUT_FILE, write_foxglove_layout
from agrisort_logs.write.tables import TrackTables
from tracker import Tracks

__all__ = ["OUTPUT_FILES", "CameraTopics", "RunOutputs", "refuse_inside", "remove_stale"]

OUTPUT_FILES = frozenset(
    {
        "annotated.mcap",
        "annotated.bag",
        "tracks.parquet",
        "detections.parquet",
        "motion.parquet",
        "bunches.parquet",
        "yield.parquet",
        LAYOUT_FILE,
        "summary.json",
    }
)
"""The files of a recording's output folder; a folder holding anything else is never replaced."""


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return not _zombie(pid)


def _zombie(pid: int) -> bool:
    """A process that has exited but not been reaped yet (a killed run's orphan, until init reaps it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False  # no /proc (not Linux): take the signal's word for it
    return stat[stat.rfind(")") + 2 :].startswith(("Z", "X"))


def remove_stale(final: Path, any_process: bool = False) -> list[Path]:
    """Remove the staging and replaced folders that killed runs into ``final`` left beside it.

    Only folders of this tool's naming (``.<name>.<pid>.<random>.tmp`` or ``.old``) whose process is
    gone are removed; a run still going on keeps its own.

    Args:
        final: The output folder.
        any_process: Remove them whatever their process (one on another machine of a cluster, whose
            task the caller has stopped).

    Returns:
        The folders removed.
    """
    pattern = re.compile(rf"^\.{re.escape(final.name)}\.(\d+)\.[A-Za-z0-9_]+\.(tmp|old)$")
    removed: list[Path] = []
    try:
        entries = list(final.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if (
            m
            and entry.is_dir()
            and not entry.is_symlink()
            and (any_process or not _pid_alive(int(m.group(1))))
        ):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


class CameraTopics:
    """The output topics of one camera and their writer ids.

    Args:
        image_topic: The camera's image topic.
    """

    def __init__(self, image_topic: str) -> None:
        base = image_topic.rstrip("/")
        self.image_topic = image_topic
        self.annotations = f"{base}/agrisort/annotations"
        self.tracks = f"{base}/agrisort/tracks"
        self.detections = f"{base}/agrisort/detections"
        self.track_count = f"{base}/agrisort/track_count"
        self.annotations_id = -1
        self.tracks_id = -1
        self.track_count_id = -1
        self.detections_id = -1  # written only with ``process --model --save-detections``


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
        whole_chunks=True,  # every message is copied (process_recording's loop)
    )


class RunOutputs:
    """The annotated copy of a recording, its Parquet tables, the summary and ``foxglove-layout.json``.

    Args:
        rec: The open recording.
        out_dir: The recording's output folder, ``OUT/<name>`` (it appears at :meth:`install`).
        store: The run's type store (input definitions and the output types).
        name: The ``recording`` column of the tables (default: the recording's stem).

    Raises:
        OutputError: The folder cannot be created, or ``out_dir`` holds files that are not outputs.
    """

    def __init__(self, rec: Recording, out_dir: Path, store: Typestore, name: str | None = None) -> None:
        self.rec = rec
        self.out_dir = out_dir
        self.store = store
        self.saves_detections = False
        self.cameras: list[CameraTopics] = []
        # whether the store's output types are the layouts packed directly, asked once for the whole run
        self._direct = fits(store, ANNOTATIONS_TYPE) and fits(store, DETECTIONS_TYPE)
        _check_replaceable(out_dir)
        try:
            out_dir.parent.mkdir(parents=True, exist_ok=True)
            remove_stale(out_dir)
            prefix = f".{out_dir.name}.{os.getpid()}."
            self.staging = make_temp_folder(out_dir.parent, prefix)
        except OSError as err:
            raise OutputError(
                f"{out_dir}: cannot create the output folder ({err.strerror}); choose another --out"
            ) from err
        try:
            self.writer = _annotated_writer(rec, self.staging)
            self.tables = TrackTables(self.staging, name or recording_stem(rec.path))
        except BaseException:
            shutil.rmtree(self.staging, ignore_errors=True)
            raise

    @property
    def paths(self) -> dict[str, str]:
        """Each output's final path, by name."""
        t = self.tables
        files = {
            "annotated": self.writer.path,
            "tracks": t.tracks.path,
            "detections": t.detections.path,
            "motion": t.motion.path,
        }
        out = {k: str(self.out_dir / p.name) for k, p in files.items()}
        out["bunches"] = str(self.out_dir / "bunches.parquet")
        out["yield"] = str(self.out_dir / "yield.parquet")
        out["summary"] = str(self.out_dir / "summary.json")
        out["foxglove_layout"] = str(self.out_dir / LAYOUT_FILE)
        return out

    @property
    def summary_path(self) -> Path:
        """Where ``summary.json`` is written before :meth:`install`."""
        return self.staging / "summary.json"

    def start(self, cameras: list[CameraTopics], detections: bool = False) -> None:
        """Register every input topic, each camera's output topics, and copy metadata and attachments.

        ``detections``: also a topic per camera for the detections a model gave (``--save-detections``).
        """
        w = self.writer
        for info in self.rec.topics.values():
            w.add_input_topic(info, self.store)
        self.saves_detections = detections
        self.cameras = list(cameras)
        for cam in cameras:
            cam.annotations_id = w.add_output_topic(cam.annotations, ANNOTATIONS_TYPE, self.store)
            cam.tracks_id = w.add_output_topic(cam.tracks, DETECTIONS_TYPE, self.store)
            cam.track_count_id = w.add_output_topic(cam.track_count, TRACK_COUNT_TYPE, self.store)
            if detections:
                cam.detections_id = w.add_output_topic(cam.detections, DETECTIONS_TYPE, self.store)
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
        """Write one frame's tracks as ImageAnnotations, Detection2DArray and UInt32 (how many) messages."""
        version = self.rec.ros_version
        ids = tracks.ids
        self.writer.write(
            cam.annotations_id,
            log_time,
            encode_annotations(
                self.store,
                version,
                stamp_ns,
                tracks.boxes,
                ids,
                tracks.coasting,
                tracks.scores,
                direct=self._direct,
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
                ids=[str(i) for i in np.asarray(ids, np.int64).tolist()],
                direct=self._direct,
            ),
        )
        self.writer.write(cam.track_count_id, log_time, encode_track_count(self.store, version, len(tracks)))

    def add_detections(
        self, cam: CameraTopics, log_time: int, stamp_ns: int, frame_id: str, detections: Detections
    ) -> None:
        """Write a model's detections of one frame as a Detection2DArray message (class ids as ids)."""
        self.writer.write(
            cam.detections_id,
            log_time,
            encode_detections(
                self.store,
                self.rec.ros_version,
                stamp_ns,
                frame_id,
                detections.boxes,
                detections.scores,
                class_ids=list(detections.class_ids) or None,
                direct=self._direct,
            ),
        )

    def commit(self) -> None:
        """Finish every file in the staging folder, and write the Foxglove layout of the run's cameras.

        Raises:
            OutputError: A file cannot be finished.
        """
        self.writer.commit()
        self.tables.commit()
        if self.cameras:
            write_foxglove_layout(self.staging / LAYOUT_FILE, self.cameras)

    def install(self) -> None:
        """Rename the staging folder to ``out_dir``, replacing an earlier run's outputs there.

        Raises:
            OutputError: The folder cannot be renamed.
        """
        final = self.out_dir
        old = self.staging.with_suffix(".old")
        try:
            _check_replaceable(final)
            if final.exists():
                os.replace(final, old)
            os.replace(self.staging, final)
        except OSError as err:
            if old.exists() and not final.exists():
                os.replace(old, final)  # the earlier outputs stay as they were
            self.abort()
            raise OutputError(
                f"{final}: cannot move the finished outputs into place ({err.strerror})"
            ) from err
        shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        """Drop every partial file and the staging folder."""
        self.writer.abort()
        self.tables.abort()
        shutil.rmtree(self.staging, ignore_errors=True)


def _check_replaceable(final: Path) -> None:
    """Refuse to replace anything but an earlier run's output folder."""
    if not final.exists() and not final.is_symlink():
        return
    if final.is_symlink() or not final.is_dir():
        raise OutputError(f"{final}: exists and is not an output folder; move it or choose another --out")
    try:
        others = sorted(p.name for p in final.iterdir() if p.name not in OUTPUT_FILES)
    except OSError as err:
        raise OutputError(f"{final}: cannot read the folder ({err.strerror}); choose another --out") from err
    if others:
        raise OutputError(
            f"{final}: holds files that are not outputs of this tool ({', '.join(others[:3])}); "
            "move them or choose another --out, so that nothing of yours is replaced"
        )


def refuse_inside(rec: Recording, out_dir: Path) -> None:
    """Refuse outputs inside a bag folder: the input is never changed.

    Raises:
        UsageError: ``out_dir`` is inside the recording's folder.
    """
    folder = Path(rec.path).resolve()
    if folder.is_dir() and out_dir.resolve().is_relative_to(folder):
        raise UsageError(
            f"{out_dir}: is inside the bag folder {rec.path}; choose an --out outside it, "
            "so that the recording stays as it was"
        )
