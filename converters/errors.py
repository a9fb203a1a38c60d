"""Exceptions raised by the converters package."""

from __future__ import annotations

from agrisort_logs.errors import AgrisortLogsError

__all__ = [
    "ConversionError",
    "CvatExportError",
    "InputKindError",
    "RecordingConversionError",
    "TracksSourceError",
    "VideoError",
]


class ConversionError(AgrisortLogsError):
    """An input cannot be converted (missing, unreadable, or in an unknown layout).

    It derives from :class:`agrisort_logs.errors.AgrisortLogsError`, the one root the command line catches.
    """


class InputKindError(ConversionError):
    """What the input is, or what to make of it, cannot be told from its path (or is not supported)."""


class RecordingConversionError(ConversionError):
    """A recording cannot be converted to another format (a type without a definition, a bad message)."""


class VideoError(ConversionError):
    """A video file cannot be opened or read, or an MP4 cannot be written."""


class CvatExportError(ConversionError):
    """A CVAT "MOT 1.1" export is missing its ground truth or has a malformed file."""


class TracksSourceError(ConversionError):
    """A processed output has no tracks to convert or draw (no tracks topic, no tracks.parquet, no camera)."""
