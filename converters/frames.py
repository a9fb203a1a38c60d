"""Writing a field recording frame by frame: the core that every frame converter shares.

The recording carries one image topic (``sensor_msgs/msg/CompressedImage`` or ``sensor_msgs/msg/Image``)
and, optionally, one ``vision_msgs/msg/Detection2DArray`` topic with each frame's detections, the way a
robot's camera driver and detector publish them, and any :class:`SideTopic`. It is written frame by frame
(bounded memory), in log-time order, to a temporary name next to the output that is renamed at the end, so
the output is there whole or not at all.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
from mcap.exceptions import McapError
from rosbags.rosbag1 import WriterError as Rosbag1WriterError
from rosbags.rosbag2 import WriterError as Rosbag2WriterError
from rosbags.serde import SerdeError
from rosbags.typesys.base import TypesysError
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, make_typestore
from converters.errors import ConversionError
from converters.formats import check_options, check_out, open_writer
from converters.messages import FrameMessages, SourceFrame

__all__ = [
    "DEFAULT_START_NS",
    "RecordingInfo",
    "SideTopic",
    "default_image_topic",
    "write_source_frames",
]

DEFAULT_START_NS = 1_700_000_000_000_000_000
"""Header stamp of frame 0 unless told otherwise (2023-11-14T22:13:20Z)."""

_WRITE_ERRORS = (
    OSError,
    ValueError,
    AgrisortLogsError,
    McapError,
    Rosbag1WriterError,
    Rosbag2WriterError,
    SerdeError,
    TypesysError,
    cv2.error,
)


@dataclass(frozen=True)
class SideTopic:
    """A topic written beside the images (a depth camera, GNSS, a row topic...).

    Attributes:
        topic: Its name.
        msgtype: Its message type (``pkg/msg/Type``, in the recording's type store).
        message: ``(store, ros_version, frame index, stamp_ns)`` -> the message object to write just before
            that frame's image, logged at its stamp, or None for none at that frame; bytes are written
            as they are (a message as a faulty driver serialized it).
    """

    topic: str
    msgtype: str
    message: Callable[[Typestore, int, int, int], object | None]


@dataclass(frozen=True)
class RecordingInfo:
    """What was written.

    Attributes:
        path: The recording: a file (mcap, ros1) or a bag folder (ros2-mcap, ros2-db3).
        fmt: Its format, one of :data:`FORMATS`.
        image: The image kind, one of :data:`IMAGE_KINDS`.
        image_topic: The image topic.
        detections_topic: The detections topic, or None when none was written.
        frames: Number of image messages written (dropped frames excluded).
        width: Image width in pixels.
        height: Image height in pixels.
        fps: Frame rate the stamps were computed from.
        start_ns: Header stamp of frame 0, in nanoseconds.
        bytes: Size of the file, or of all files in the folder.
    """

    path: Path
    fmt: str
    image: str
    image_topic: str
    detections_topic: str | None
    frames: int
    width: int
    height: int
    fps: float
    start_ns: int
    bytes: int


def default_image_topic(image: str) -> str:
    """The image topic a camera driver would use for ``image``.

    Args:
        image: An image kind, one of :data:`IMAGE_KINDS`.

    Returns:
        ``/camera/color/image_raw/compressed`` for jpeg and png, ``/camera/color/image_raw`` otherwise.
    """
    return "/camera/color/image_raw/compressed" if image in ("jpeg", "png") else "/camera/color/image_raw"


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def write_source_frames(
    frames: Iterable[SourceFrame],
    out: Path,
    *,
    fps: float,
    fmt: str = "mcap",
    image: str = "jpeg",
    image_topic: str | None = None,
    detections_topic: str | None = "/camera/detections",
    frame_id: str = "camera_color_optical_frame",
    start_ns: int = DEFAULT_START_NS,
    max_frames: int | None = None,
    drop_frames: Sequence[int] = (),
    detections_latency_ns: int = 0,
    chunk_size: int | None = None,
    compression: str | None = None,
    size_hint: tuple[int, int] = (0, 0),
    side_topics: Sequence[SideTopic] = (),
) -> RecordingInfo:
    """Write frames (image files or arrays, with their detections) to a recording, one at a time.

    Frame k is stamped ``start_ns + offset_ns`` where the frame has an ``offset_ns`` (a video's own
    timestamps), else ``start_ns + round(k * 1e9 / fps)``, and logged at that stamp; its detections go into
    one Detection2DArray with the same stamp, logged ``detections_latency_ns`` later.

    Args:
        frames: The frames, their indices increasing (a gap is a dropped frame); consumed lazily.
        out: The recording (a file for mcap and ros1, a folder for ros2-mcap and ros2-db3); an existing
            recording there is replaced.
        fps: Frame rate of the stamps (and of the recording's description).
        fmt: One of :data:`converters.formats.FORMATS`.
        image: One of :data:`converters.messages.IMAGE_KINDS`.
        image_topic: The image topic (default: :func:`default_image_topic` of ``image``).
        detections_topic: The Detection2DArray topic, or None for images only.
        frame_id: ``header.frame_id`` of every message.
        start_ns: Stamp of frame 0, in nanoseconds.
        max_frames: Stop before frame index ``max_frames``.
        drop_frames: Frame indices to leave out (the others keep their stamps).
        detections_latency_ns: Log each detection message this long after its frame's stamp (>= 0).
        chunk_size: Chunk size in bytes (mcap and ros1 only).
        compression: As :func:`converters.formats.check_options` allows for ``fmt``.
        size_hint: (width, height) reported when no frame was decoded (files copied as they are).
        side_topics: More topics, each frame's message written just before its image.

    Returns:
        What was written.

    Raises:
        ConversionError: A bad option, a bad frame, or the recording cannot be written.
    """
    check_options(fmt, image, fps, detections_latency_ns, chunk_size, compression)
    topic = image_topic or default_image_topic(image)
    if topic == detections_topic:
        raise ConversionError(f"the image and detections topics must differ, both are {topic!r}")
    out = Path(out)
    check_out(out, fmt)
    ros_version = 1 if fmt == "ros1" else 2
    store = make_typestore(ros_version)
    messages = FrameMessages(store, ros_version, image, frame_id)
    dropped = set(drop_frames)
    try:
        sink = open_writer(out, fmt, store, chunk_size, compression)
    except _WRITE_ERRORS as err:
        raise ConversionError(f"{out}: cannot start writing the recording ({err})") from err
    written = 0
    try:
        image_ch = sink.add_output_topic(topic, messages.image_type, store)
        det_ch = sink.add_output_topic(detections_topic, DETECTIONS_TYPE, store) if detections_topic else -1
        side_ch = [sink.add_output_topic(t.topic, t.msgtype, store) for t in side_topics]
        sequence: dict[int, int] = dict.fromkeys([image_ch, det_ch, *side_ch], 0)
        serialize = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr

        def write(channel: int, log_ns: int, data: bytes) -> None:
            sink.write(channel, log_ns, data, sequence=sequence[channel])
            sequence[channel] += 1

        pending: list[tuple[int, int, bytes]] = []  # detections not yet due: (log time, order, data)
        last = -1
        for frame in frames:
            k = frame.index
            if k <= last:
                raise ConversionError(f"{out}: frame indices must increase, got {k} after {last}")
            last = k
            if max_frames is not None and k >= max_frames:
                break
            if k in dropped:
                continue
            offset = frame.offset_ns if frame.offset_ns is not None else round(k * 1e9 / fps)
            stamp = start_ns + offset
            data = messages.image_message(frame, stamp)
            while pending and pending[0][0] <= stamp:
                t, _, det = heapq.heappop(pending)
                write(det_ch, t, det)
            for ch, side in zip(side_ch, side_topics, strict=True):
                obj = side.message(store, ros_version, k, stamp)
                if obj is not None:
                    write(ch, stamp, obj if isinstance(obj, bytes) else bytes(serialize(obj, side.msgtype)))
            write(image_ch, stamp, data)
            written += 1
            if detections_topic:
                det = messages.detections_message(frame, stamp)
                heapq.heappush(pending, (stamp + detections_latency_ns, k, det))
        while pending:
            t, _, det = heapq.heappop(pending)
            write(det_ch, t, det)
        if written == 0:
            raise ConversionError(f"{out}: no frames to write (all dropped, or max_frames is 0)")
        sink.commit()  # the recording appears whole under its name (an old one there is replaced)
    except BaseException as err:
        sink.abort()
        if isinstance(err, _WRITE_ERRORS) and not isinstance(err, ConversionError):
            raise ConversionError(f"{out}: cannot write the recording ({type(err).__name__}: {err})") from err
        raise
    width, height = (messages.width, messages.height) if messages.width else size_hint
    return RecordingInfo(
        path=out,
        fmt=fmt,
        image=image,
        image_topic=topic,
        detections_topic=detections_topic,
        frames=written,
        width=width,
        height=height,
        fps=fps,
        start_ns=start_ns,
        bytes=_size(out),
    )
