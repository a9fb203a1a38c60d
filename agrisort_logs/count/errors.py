"""Exception classes of the counting stage, each derived from agrisort_logs.errors.AgrisortLogsError."""

from __future__ import annotations

from agrisort_logs.errors import AgrisortLogsError, EncodingError, FrameError

__all__ = [
    "BunchesFileError",
    "BunchesTableError",
    "CameraInfoError",
    "DepthEncodingError",
    "DepthFrameError",
    "RowMapError",
    "RowMetadataError",
    "RowRangesError",
    "TracksTableError",
]


class TracksTableError(AgrisortLogsError):
    """A tracks table lacks a column the counting stage needs, or holds it with the wrong type."""


class BunchesTableError(AgrisortLogsError):
    """A bunches table lacks a column the yield table needs, or holds it with the wrong type."""


class BunchesFileError(AgrisortLogsError):
    """A processed folder has no ``bunches.parquet``, or it cannot be read as a bunches table."""


class RowRangesError(AgrisortLogsError):
    """A rows CSV (recording, row id, start, end) is missing, malformed or has overlapping ranges."""


class RowMetadataError(AgrisortLogsError):
    """A recording's metadata has no usable value under the key that names its row."""


class RowMapError(AgrisortLogsError):
    """A row map (GeoJSON of row lines in lon/lat) is missing, malformed or has bad or duplicate rows."""


class DepthEncodingError(EncodingError):
    """A depth topic uses an encoding or compressed format that depth decoding does not read."""


class DepthFrameError(FrameError):
    """One depth frame cannot be decoded (corrupt data, or data that does not match its header)."""


class CameraInfoError(AgrisortLogsError):
    """A camera info message has no usable intrinsics (no camera matrix, or an uncalibrated camera)."""
