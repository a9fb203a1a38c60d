"""A MOT-format sequence (or a stream of frames) to a field recording: MCAP, ROS 2 bag or ROS 1 bag.

The recording carries one image topic (``sensor_msgs/msg/CompressedImage`` or ``sensor_msgs/msg/Image``)
and, optionally, one ``vision_msgs/msg/Detection2DArray`` topic with each frame's detections, the way a
robot's camera driver and detector publish them. It is written frame by frame (bounded memory), in
log-time order, to a temporary name next to the output that is renamed at the end, so the output is
there whole or not at all.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from mcap.exceptions import McapError
from numpy.typing import NDArray
from rosbags.rosbag1 import WriterError as Rosbag1WriterError
from rosbags.rosbag2 import WriterError as Rosbag2WriterError
from rosbags.serde import SerdeError
from rosbags.typesys.base import TypesysError
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.mot import FrameDetections, frame_paths, read_detections, read_sequence_info
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, make_typestore
from converters.errors import ConversionError
from converters.formats import FORMATS, check_options, check_out, open_writer
from converters.messages import (
    COMPRESSED_IMAGE_TYPE,
    IMAGE_KINDS,
    RAW_IMAGE_TYPE,
    FrameMessages,
    SourceFrame,
)

__all__ = [
    "COMPRESSED_IMAGE_TYPE",
    "DEFAULT_START_NS",
    "FORMATS",
    "IMAGE_KINDS",
    "RAW_IMAGE_TYPE",
    "RecordingInfo",
    "SideTopic",
    "default_image_topic",
    "sequence_to_recording",
    "write_frames_recording",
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
Frame = tuple[int, NDArray[np.uint8], NDArray[np.float64], NDArray[np.float64]]
"""0-based frame index, BGR image (H, W, 3), boxes (N, 4) [x1, y1, x2, y2] in pixels, scores (N,)."""


@dataclass(frozen=True)
class SideTopic:
    """A topic written beside the images (a depth camera, GNSS, a row topic...).

    Attributes:
        topic: Its name.
        msgtype: Its message type (``pkg/msg/Type``, in the recording's type store).
        message: ``(store, ros_version, frame index, stamp_ns)`` -> the message object to write just before
            that frame's image, logged at its stamp, or None for none at that frame.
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


def _write(
    frames: Iterator[SourceFrame],
    out: Path,
    *,
    fps: float,
    fmt: str,
    image: str,
    image_topic: str | None,
    detections_topic: str | None,
    frame_id: str,
    start_ns: int,
    max_frames: int | None,
    drop_frames: Sequence[int],
    detections_latency_ns: int,
    chunk_size: int | None,
    compression: str | None,
    size_hint: tuple[int, int] = (0, 0),
    side_topics: Sequence[SideTopic] = (),
) -> RecordingInfo:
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
            stamp = start_ns + round(k * 1e9 / fps)
            data = messages.image_message(frame, stamp)
            while pending and pending[0][0] <= stamp:
                t, _, det = heapq.heappop(pending)
                write(det_ch, t, det)
            for ch, side in zip(side_ch, side_topics, strict=True):
                obj = side.message(store, ros_version, k, stamp)
                if obj is not None:
                    write(ch, stamp, bytes(serialize(obj, side.msgtype)))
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


def write_frames_recording(
    frames: Iterable[Frame],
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
) -> RecordingInfo:
    """Write frames given as arrays to a recording, one frame at a time.

    Args:
        frames: ``(k, bgr, boxes, scores)`` per frame: the 0-based frame index (increasing; it sets the
            stamp, so a gap is a dropped frame), a BGR uint8 (H, W, 3) image, (N, 4) boxes
            [x1, y1, x2, y2] in pixels and (N,) scores. Consumed lazily, so a generator keeps memory
            bounded.
        out: The recording to write (a file for mcap and ros1, a folder for ros2-mcap and ros2-db3);
            an existing recording there is replaced.
        fps: Frame rate: frame k is stamped ``start_ns + round(k * 1e9 / fps)``.
        fmt: One of :data:`FORMATS`.
        image: One of :data:`IMAGE_KINDS`; jpeg and png are encoded with cv2.
        image_topic: The image topic (default: :func:`default_image_topic` of ``image``).
        detections_topic: The Detection2DArray topic, or None for images only.
        frame_id: ``header.frame_id`` of every message.
        start_ns: Stamp of frame 0, in nanoseconds.
        max_frames: Stop before frame index ``max_frames``.
        drop_frames: Frame indices to leave out (the others keep their stamps).
        detections_latency_ns: Log each detection message this long after its frame's stamp (>= 0).
        chunk_size: Chunk size in bytes (mcap and ros1 only; default: the writer's 1 MiB).
        compression: None, "zstd" or "lz4" (mcap); "zstd" (ros2-mcap: chunks, ros2-db3: messages);
            "bz2" or "lz4" (ros1).

    Returns:
        What was written.

    Raises:
        ConversionError: A bad option, a bad frame, or the recording cannot be written.
    """
    gen = (
        SourceFrame(
            int(k),
            None,
            np.asarray(bgr),
            np.asarray(boxes, np.float64).reshape(-1, 4),
            np.asarray(scores, np.float64).reshape(-1),
        )
        for k, bgr, boxes, scores in frames
    )
    return _write(
        gen,
        out,
        fps=fps,
        fmt=fmt,
        image=image,
        image_topic=image_topic,
        detections_topic=detections_topic,
        frame_id=frame_id,
        start_ns=start_ns,
        max_frames=max_frames,
        drop_frames=drop_frames,
        detections_latency_ns=detections_latency_ns,
        chunk_size=chunk_size,
        compression=compression,
    )


def sequence_to_recording(
    seq_dir: Path,
    out: Path,
    *,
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
    side_topics: Sequence[SideTopic] = (),
) -> RecordingInfo:
    """Convert a MOT-format sequence folder into a field recording, one frame at a time.

    Frame k (0-based, in img1 order) is stamped ``start_ns + round(k * 1e9 / frameRate)`` and logged at
    that stamp; its det.txt boxes (MOT frame k + 1) go into one Detection2DArray with the same stamp,
    logged ``detections_latency_ns`` later. With ``image="jpeg"`` and .jpg files the file bytes are
    copied into the messages as they are.

    Args:
        seq_dir: The sequence folder (seqinfo.ini, img1/, det/det.txt).
        out: The recording to write (a file for mcap and ros1, a folder for ros2-mcap and ros2-db3);
            an existing recording there is replaced.
        fmt: One of :data:`FORMATS`.
        image: One of :data:`IMAGE_KINDS`.
        image_topic: The image topic (default: :func:`default_image_topic` of ``image``).
        detections_topic: The Detection2DArray topic, or None for images only (det.txt is then not read).
        frame_id: ``header.frame_id`` of every message.
        start_ns: Stamp of frame 0, in nanoseconds.
        max_frames: Only the first ``max_frames`` frames of the sequence (dropped ones included).
        drop_frames: 0-based frame indices to leave out, to simulate dropped frames.
        detections_latency_ns: Log each detection message this long after its frame's stamp (>= 0).
        chunk_size: Chunk size in bytes (mcap and ros1 only; default: the writer's 1 MiB).
        compression: None, "zstd" or "lz4" (mcap); "zstd" (ros2-mcap: chunks, ros2-db3: messages);
            "bz2" or "lz4" (ros1).
        side_topics: More topics, each frame's message written just before its image.

    Returns:
        What was written.

    Raises:
        ConversionError: The sequence is missing or malformed, an image cannot be read, a bad option,
            or the recording cannot be written.
    """
    seq_dir = Path(seq_dir)
    try:
        info = read_sequence_info(seq_dir)
        dets = (
            read_detections(seq_dir / "det" / "det.txt", info.length) if detections_topic is not None else {}
        )
    except AgrisortLogsError as err:
        hint = "; pass detections_topic=None for images only" if "det.txt" in str(err) else ""
        raise ConversionError(f"{err}{hint}") from err
    paths = frame_paths(info)
    if max_frames is not None:
        paths = paths[: max(0, max_frames)]
    for p in paths:
        if not p.is_file():
            raise ConversionError(f"{p}: image not found ({len(paths)} frames per seqinfo.ini)")
    empty = FrameDetections.empty()

    def gen() -> Iterator[SourceFrame]:
        for k, path in enumerate(paths):
            d = dets.get(k + 1, empty)
            yield SourceFrame(k, path, None, d.boxes, d.scores)

    return _write(
        gen(),
        out,
        fps=info.frame_rate,
        fmt=fmt,
        image=image,
        image_topic=image_topic,
        detections_topic=detections_topic,
        frame_id=frame_id,
        start_ns=start_ns,
        max_frames=max_frames,
        drop_frames=drop_frames,
        detections_latency_ns=detections_latency_ns,
        chunk_size=chunk_size,
        compression=compression,
        size_hint=(info.width, info.height),
        side_topics=side_topics,
    )
