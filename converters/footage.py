"""Footage without ROS (a video file, a folder of images) to a field recording that ``process`` reads.

A video's frames are stamped with the video's own timestamps (``CAP_PROP_POS_MSEC`` of each decoded frame,
so a phone's variable frame rate is kept); a folder's images, in natural name order, ``1 / fps`` apart.
Detections, where given as a MOT ``det.txt`` (frame 1 = the first frame), go into a Detection2DArray topic.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.mot import FrameDetections, read_detections
from agrisort_logs.recording.opening import natural_key
from converters.errors import ConversionError, VideoError
from converters.formats import MAX_FPS, MIN_FPS
from converters.frames import DEFAULT_START_NS, RecordingInfo, write_source_frames
from converters.images import IMAGE_SUFFIXES
from converters.messages import SourceFrame

__all__ = ["VIDEO_SUFFIXES", "image_files", "images_to_recording", "video_to_recording"]

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".m4v", ".webm")
"""Video files this converter opens (with OpenCV's FFmpeg backend)."""

_DEFAULT_DETECTIONS_TOPIC = "/camera/detections"


def _detections(path: Path | None) -> dict[int, FrameDetections]:
    if path is None:
        return {}
    try:
        return read_detections(path)
    except AgrisortLogsError as err:
        raise ConversionError(str(err)) from err


def image_files(folder: Path) -> list[Path]:
    """The images of a folder (.jpg, .jpeg, .png), in natural name order (``frame_2`` before ``frame_10``).

    Raises:
        ConversionError: The folder cannot be listed or holds no images.
    """
    try:
        files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    except OSError as err:
        raise ConversionError(f"{folder}: cannot list the folder ({err.strerror})") from err
    if not files:
        raise ConversionError(f"{folder}: no .jpg/.jpeg/.png images found; give a folder of frames")
    return sorted(files, key=natural_key)


def images_to_recording(
    folder: Path,
    out: Path,
    *,
    fps: float = 10.0,
    fmt: str = "mcap",
    image: str | None = None,
    detections: Path | None = None,
    image_topic: str | None = None,
    detections_topic: str = _DEFAULT_DETECTIONS_TOPIC,
    start_ns: int = DEFAULT_START_NS,
    compression: str | None = None,
) -> RecordingInfo:
    """Write a folder of images as a recording: one CompressedImage per file, ``1 / fps`` apart.

    JPEG files go in as they are (``image="jpeg"``, the default for them), PNG files too (``"png"``).

    Args:
        folder: The images (.jpg, .jpeg, .png), in natural name order.
        out: The recording (see :func:`converters.frames.write_source_frames`).
        fps: Their frame rate.
        fmt: The recording format (``mcap``, ``ros2-mcap``, ``ros2-db3``, ``ros1``).
        image: The image kind (default: ``png`` for PNG files, else ``jpeg``).
        detections: A MOT det.txt for these images (frame 1 = the first image): a detections topic.
        image_topic: The image topic (default ``/camera/color/image_raw/compressed``).
        detections_topic: The Detection2DArray topic (written only with ``detections``).
        start_ns: Stamp of the first image.
        compression: The recording's compression (see :func:`converters.formats.check_options`).

    Returns:
        What was written.

    Raises:
        ConversionError: No images, a bad det.txt or option, or the recording cannot be written.
    """
    files = image_files(Path(folder))
    kind = image or ("png" if all(p.suffix.lower() == ".png" for p in files) else "jpeg")
    dets = _detections(detections)
    if dets and max(dets) > len(files):
        raise ConversionError(f"{detections}: frame {max(dets)} is beyond the folder's {len(files)} images")
    empty = FrameDetections.empty()
    frames = (
        SourceFrame(k, p, None, dets.get(k + 1, empty).boxes, dets.get(k + 1, empty).scores)
        for k, p in enumerate(files)
    )
    return write_source_frames(
        frames,
        out,
        fps=fps,
        fmt=fmt,
        image=kind,
        image_topic=image_topic,
        detections_topic=detections_topic if detections is not None else None,
        start_ns=start_ns,
        compression=compression,
    )


def _video_frames(
    cap: cv2.VideoCapture, video: Path, fps: float, dets: dict[int, FrameDetections], max_frames: int | None
) -> Iterator[SourceFrame]:
    """The frames of an open video, each with its own timestamp after the first one's."""
    empty = FrameDetections.empty()
    period = round(1e9 / fps)
    k, first, last = 0, None, None
    repaired = 0
    while max_frames is None or k < max_frames:
        ok, bgr = cap.read()
        if not ok:
            break
        ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        stamp = round(ms * 1e6) if np.isfinite(ms) else -1
        if first is None:
            first = stamp if stamp >= 0 else 0
        offset = stamp - first
        if last is not None and offset <= last:  # no timestamp, or one out of order: one period on
            offset = last + period
            repaired += 1
        last = offset
        d = dets.get(k + 1, empty)
        yield SourceFrame(k, None, np.asarray(bgr, np.uint8), d.boxes, d.scores, offset_ns=offset)
        k += 1
    if k == 0:
        raise VideoError(
            f"{video}: no frame could be decoded; check that it is a video OpenCV's FFmpeg reads"
        )
    listed = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    if max_frames is None and listed > k + 1:
        log.warning(
            "%s: %d of the %d frames its header lists decoded; the rest is left out", video, k, listed
        )
    if repaired:
        log.warning(
            "%s: %d frames had no increasing timestamp; each was stamped one period on", video, repaired
        )


def video_to_recording(
    video: Path,
    out: Path,
    *,
    fmt: str = "mcap",
    image: str = "jpeg",
    detections: Path | None = None,
    image_topic: str | None = None,
    detections_topic: str = _DEFAULT_DETECTIONS_TOPIC,
    start_ns: int = DEFAULT_START_NS,
    max_frames: int | None = None,
    compression: str | None = None,
) -> RecordingInfo:
    """Write a video file (mp4, mov, mkv...) as a recording, each frame stamped with the video's own time.

    Frame k is stamped ``start_ns + (t_k - t_0)``, ``t_k`` its presentation time in the video
    (``CAP_PROP_POS_MSEC`` once decoded); a frame whose time does not increase is stamped one period
    (``1 / CAP_PROP_FPS``) after the one before. The frames are decoded and re-encoded (JPEG, quality 95).

    Args:
        video: The video file.
        out: The recording (see :func:`converters.frames.write_source_frames`).
        fmt: The recording format (``mcap``, ``ros2-mcap``, ``ros2-db3``, ``ros1``).
        image: The image kind (``jpeg``, ``png``, or a raw encoding).
        detections: A MOT det.txt for the video's frames (frame 1 = the first frame): a detections topic.
        image_topic: The image topic (default: the camera driver's name for ``image``).
        detections_topic: The Detection2DArray topic (written only with ``detections``).
        start_ns: Stamp of the first frame.
        max_frames: Only the first ``max_frames`` frames.
        compression: The recording's compression (see :func:`converters.formats.check_options`).

    Returns:
        What was written (``fps`` is the video's nominal frame rate).

    Raises:
        VideoError: The video cannot be opened or has no decodable frame.
        ConversionError: A bad det.txt or option, or the recording cannot be written.
    """
    video = Path(video)
    if not video.is_file():
        raise VideoError(f"{video}: no such video file")
    dets = _detections(detections)
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own lines would break one-line errors
    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise VideoError(f"{video}: OpenCV cannot open this video; convert it to mp4 (H.264) and retry")
        nominal = float(cap.get(cv2.CAP_PROP_FPS))
        fps = nominal if MIN_FPS <= nominal <= MAX_FPS else 30.0  # no real rate: 30 fps
        return write_source_frames(
            _video_frames(cap, video, fps, dets, max_frames),
            out,
            fps=fps,
            fmt=fmt,
            image=image,
            image_topic=image_topic,
            detections_topic=detections_topic if detections is not None else None,
            start_ns=start_ns,
            compression=compression,
        )
    finally:
        cap.release()
