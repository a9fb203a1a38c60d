"""The recording formats a converter writes, their options, and the writer of each."""

from __future__ import annotations

from pathlib import Path

from rosbags.typesys.store import Typestore

from agrisort_logs.write import BagWriter, McapWriter, RecordingWriter, Rosbag2Writer
from converters.errors import ConversionError
from converters.messages import IMAGE_KINDS

__all__ = ["FORMATS", "MAX_FPS", "MIN_FPS", "check_fps", "check_options", "check_out", "open_writer"]

FORMATS = ("mcap", "ros2-mcap", "ros2-db3", "ros1")
"""Output formats: a bare ROS 2 MCAP file, ROS 2 bag folders (mcap or sqlite3 storage), a ROS 1 bag."""

COMPRESSIONS = {
    "mcap": ("zstd", "lz4"),
    "ros2-mcap": ("zstd",),
    "ros2-db3": ("zstd",),
    "ros1": ("bz2", "lz4"),
}


def open_writer(
    target: Path, fmt: str, store: Typestore, chunk_size: int | None, compression: str | None
) -> RecordingWriter:
    """The writer of one format (the same writers as ``process``'s annotated output).

    Raises:
        OutputError: The temporary file or folder cannot be created.
    """
    if fmt == "mcap":
        return McapWriter(
            target, profile="ros2", compression=compression or "", chunk_size=chunk_size or 1 << 20
        )
    if fmt == "ros1":
        return BagWriter(target, compression=compression or "", chunk_threshold=chunk_size, callerid=None)
    return Rosbag2Writer(
        target, storage="mcap" if fmt == "ros2-mcap" else "sqlite3", compression=compression or ""
    )


MIN_FPS, MAX_FPS = 0.01, 10_000.0
"""The frame rates a recording or video is written at (a frame every 100 s to 10,000 a second)."""


def check_fps(fps: float) -> None:
    """Refuse a frame rate outside :data:`MIN_FPS` to :data:`MAX_FPS` (NaN, 0, 1e-300, infinity).

    Raises:
        ConversionError: It is outside.
    """
    if not MIN_FPS <= fps <= MAX_FPS:
        raise ConversionError(f"the frame rate must be between {MIN_FPS:g} and {MAX_FPS:g}, got {fps:g}")


def check_options(
    fmt: str,
    image: str,
    fps: float,
    detections_latency_ns: int,
    chunk_size: int | None,
    compression: str | None,
) -> None:
    """Check a conversion's options before anything is written.

    Raises:
        ConversionError: An unknown format or image kind, a bad rate, latency, chunk size or compression.
    """
    if fmt not in FORMATS:
        raise ConversionError(f"unknown recording format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if image not in IMAGE_KINDS:
        raise ConversionError(f"unknown image kind {image!r}; choose one of {', '.join(IMAGE_KINDS)}")
    check_fps(fps)
    if detections_latency_ns < 0:
        raise ConversionError(f"detections_latency_ns must be >= 0, got {detections_latency_ns}")
    if chunk_size is not None and (fmt not in ("mcap", "ros1") or chunk_size <= 0):
        raise ConversionError(
            f"chunk_size must be a positive size and is for mcap and ros1 only (fmt {fmt!r})"
        )
    if compression is not None and compression not in COMPRESSIONS[fmt]:
        raise ConversionError(
            f"compression {compression!r} is not available for {fmt}; "
            f"choose None or one of {', '.join(COMPRESSIONS[fmt])}"
        )


def check_out(out: Path, fmt: str) -> None:
    """Refuse to replace anything but a recording of the same kind.

    Raises:
        ConversionError: ``out`` is a folder that is not a ROS 2 bag, or a file where a bag folder goes.
    """
    folder = fmt.startswith("ros2-")
    if out.is_dir() and not (folder and (out / "metadata.yaml").is_file()):
        raise ConversionError(f"{out}: exists and is a folder that is not a ROS 2 bag; not replacing it")
    if out.exists() and not out.is_dir() and folder:
        raise ConversionError(f"{out}: exists and is a file; a {fmt} recording is a folder")
