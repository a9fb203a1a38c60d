"""A MOT-format sequence (or a stream of frames) to a field recording: MCAP, ROS 2 bag or ROS 1 bag.

The recording carries one image topic (``sensor_msgs/msg/CompressedImage`` or ``sensor_msgs/msg/Image``)
and, optionally, one ``vision_msgs/msg/Detection2DArray`` topic with each frame's detections, the way a
robot's camera driver and detector publish them. It is written frame by frame (bounded memory), in
log-time order, to a temporary name next to the output that is renamed at the end, so the output is
there whole or not at all (:func:`converters.frames.write_source_frames`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.mot import FrameDetections, frame_paths, read_detections, read_sequence_info
from agrisort_logs.pipeline.sequence import check_declared_frames
from converters.errors import ConversionError
from converters.formats import FORMATS
from converters.frames import (
    DEFAULT_START_NS,
    RecordingInfo,
    SideTopic,
    default_image_topic,
    write_source_frames,
)
from converters.messages import (
    COMPRESSED_IMAGE_TYPE,
    IMAGE_KINDS,
    RAW_IMAGE_TYPE,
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

Frame = tuple[int, NDArray[np.uint8], NDArray[np.float64], NDArray[np.float64]]
"""0-based frame index, BGR image (H, W, 3), boxes (N, 4) [x1, y1, x2, y2] in pixels, scores (N,)."""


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
    return write_source_frames(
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
        check_declared_frames(info, max_frames)
    except AgrisortLogsError as err:
        hint = (
            "; fix det/det.txt, or move it aside to convert the images alone" if "det.txt" in str(err) else ""
        )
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

    return write_source_frames(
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
