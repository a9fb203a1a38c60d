"""Reading what ``process`` wrote into a recording: each camera's ``<image>/agrisort/...`` topics.

``annotated.mcap`` (or ``annotated.bag``) holds the input's image topics and, for each tracked camera, an
``ImageAnnotations`` topic (``<image>/agrisort/annotations``) and a ``Detection2DArray`` of the tracks
(``<image>/agrisort/tracks``), each message logged at its image's log time. A frame's index is the index of
its image message on the image topic, in log-time order, as in ``tracks.parquet``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.mot import ResultRow, write_results
from agrisort_logs.recording import MessageDecoder, Recording, TopicInfo, open_recording
from agrisort_logs.rosmsgs import ANNOTATIONS_TYPE, DETECTIONS_TYPE, decode_detections
from converters.errors import ConversionError, TracksSourceError

__all__ = [
    "ANNOTATED_NAMES",
    "AnnotatedCamera",
    "annotated_cameras",
    "annotated_recording",
    "annotated_to_mot",
    "pick_camera",
]

ANNOTATED_NAMES = ("annotated.mcap", "annotated.bag")
"""The annotated recording of a processed folder (``annotated.bag`` for ROS 1 inputs)."""

_ANNOTATIONS = "/agrisort/annotations"
_TRACKS = "/agrisort/tracks"


@dataclass(frozen=True)
class AnnotatedCamera:
    """One tracked camera of an annotated recording.

    Attributes:
        image: The image topic.
        annotations: Its ``ImageAnnotations`` topic, or None.
        tracks: Its tracks ``Detection2DArray`` topic, or None.
    """

    image: TopicInfo
    annotations: TopicInfo | None
    tracks: TopicInfo | None


def annotated_recording(path: Path) -> Path:
    """The annotated recording of a processed folder, or ``path`` itself when it is not a folder of outputs.

    Raises:
        TracksSourceError: ``path`` is a processed folder (it has a tracks.parquet) without an annotated
            recording.
    """
    if path.is_dir():
        for name in ANNOTATED_NAMES:
            if (path / name).is_file():
                return path / name
        if (path / "tracks.parquet").is_file():
            raise TracksSourceError(
                f"{path}: no annotated.mcap or annotated.bag in this processed folder; process the recording "
                "again, or give the recording and --tracks tracks.parquet"
            )
    return path


def annotated_cameras(rec: Recording) -> dict[str, AnnotatedCamera]:
    """The cameras of a recording that have ``agrisort`` output topics, by image topic."""
    by_topic = {t.topic: t for t in rec.topics.values()}
    cams: dict[str, AnnotatedCamera] = {}
    for name, image in by_topic.items():
        base = name.rstrip("/")
        ann = by_topic.get(base + _ANNOTATIONS)
        trk = by_topic.get(base + _TRACKS)
        ann = ann if ann is not None and ann.msgtype == ANNOTATIONS_TYPE else None
        trk = trk if trk is not None and trk.msgtype == DETECTIONS_TYPE else None
        if ann is not None or trk is not None:
            cams[name] = AnnotatedCamera(image, ann, trk)
    return cams


def pick_camera(rec: Recording, image_topic: str | None, need: str) -> AnnotatedCamera:
    """The camera to use: the one named, or the only one.

    Args:
        rec: The annotated recording.
        image_topic: The camera's image topic, or None for the only one.
        need: ``"annotations"`` or ``"tracks"``: the output topic the caller reads.

    Raises:
        TracksSourceError: No camera has that output topic, the one named has none, or several do and none
            was named.
    """
    cams = {k: c for k, c in annotated_cameras(rec).items() if getattr(c, need) is not None}
    if not cams:
        raise TracksSourceError(
            f"{rec.path}: no <image topic>/agrisort/{need} topic; give the annotated.mcap (or the folder) "
            "that `agrisort-logs process` wrote"
        )
    if image_topic is None:
        if len(cams) > 1:
            raise TracksSourceError(
                f"{rec.path}: several tracked cameras ({', '.join(sorted(cams))}); name one"
            )
        return next(iter(cams.values()))
    if image_topic not in cams:
        raise TracksSourceError(
            f"{rec.path}: camera {image_topic} has no agrisort/{need} topic; "
            f"choose one of {', '.join(sorted(cams))}"
        )
    return cams[image_topic]


def _track_rows(rec: Recording, cam: AnnotatedCamera) -> Iterator[ResultRow]:
    """The MOT rows of each tracks message, its frame the index of the image logged at the same time."""
    assert cam.tracks is not None
    decoder = MessageDecoder(rec.ros_version)
    frame_of: dict[int, int] = {}  # image log time -> frame index (the first image at that time)
    tracks: list[tuple[int, bytes]] = []
    k = 0
    for msg in rec.messages({cam.image.id, cam.tracks.id}):
        if msg.topic_id == cam.image.id:
            frame_of.setdefault(msg.log_time, k)
            k += 1
        else:
            tracks.append((msg.log_time, msg.data))
    for log_time, data in tracks:
        frame = frame_of.get(log_time)
        if frame is None:
            raise TracksSourceError(
                f"{rec.path}: a message of {cam.tracks.topic} at {log_time} ns has no image of "
                f"{cam.image.topic} at that time; give the annotated recording `process` wrote, unchanged"
            )
        d = decode_detections(decoder.decode(cam.tracks, data))
        for i in range(len(d.scores)):
            tid = d.track_ids[i] if i < len(d.track_ids) and d.track_ids[i] else d.class_ids[i]
            x1, y1, x2, y2 = (float(v) for v in d.boxes[i])
            yield (frame + 1, int(tid), x1, y1, x2 - x1, y2 - y1, float(d.scores[i]))


def annotated_to_mot(annotated: Path, out: Path, image_topic: str | None = None) -> int:
    """Write the tracks of an annotated recording (its ``<image>/agrisort/tracks`` topic) as MOT results.

    Frame = the image's index on its topic + 1, as :func:`converters.tables.tracks_to_mot` numbers
    tracks.parquet; coasting tracks have score 0. The boxes a tracker preset with backfill adds to earlier
    frames are in those frames' messages, as in tracks.parquet (an annotated recording from an older
    agrisort-logs may lack them: score tracks.parquet when it is there).

    Args:
        annotated: annotated.mcap or annotated.bag, or the processed folder holding it.
        out: The MOT results file to write (whole or not at all).
        image_topic: The camera (needed when several were tracked).

    Returns:
        The number of rows written.

    Raises:
        TracksSourceError: No tracks topic, or several cameras and none named.
        RecordingError: The recording cannot be read.
        ConversionError: A tracks message cannot be read, or the results cannot be written.
    """
    path = annotated_recording(Path(annotated))
    with open_recording(path) as rec:
        cam = pick_camera(rec, image_topic, "tracks")
        try:
            rows = list(_track_rows(rec, cam))
        except (ValueError, AgrisortLogsError) as err:
            if isinstance(err, ConversionError):
                raise
            raise ConversionError(f"{path}: cannot read the tracks of {cam.image.topic} ({err})") from err
    try:
        write_results(Path(out), rows)
    except AgrisortLogsError as err:
        raise ConversionError(str(err)) from err
    return len(rows)
