"""Format conversions into and out of the layouts agrisort-logs reads (``agrisort-logs convert``)."""

from converters.annotated import annotated_to_mot
from converters.bags import RecordingConversion, convert_recording
from converters.convert import ConvertOptions, ConvertResult, convert
from converters.cvat import CvatGroundTruth, cvat_to_mot
from converters.errors import (
    ConversionError,
    CvatExportError,
    InputKindError,
    RecordingConversionError,
    TracksSourceError,
    VideoError,
)
from converters.footage import images_to_recording, video_to_recording
from converters.images import IMAGE_SUFFIXES, images_to_mot
from converters.recording import RecordingInfo, sequence_to_recording, write_frames_recording
from converters.render import RenderInfo, render_tracks
from converters.tables import tracks_to_mot

__all__ = [
    "IMAGE_SUFFIXES",
    "ConversionError",
    "ConvertOptions",
    "ConvertResult",
    "CvatExportError",
    "CvatGroundTruth",
    "InputKindError",
    "RecordingConversion",
    "RecordingConversionError",
    "RecordingInfo",
    "RenderInfo",
    "TracksSourceError",
    "VideoError",
    "annotated_to_mot",
    "convert",
    "convert_recording",
    "cvat_to_mot",
    "images_to_mot",
    "images_to_recording",
    "render_tracks",
    "sequence_to_recording",
    "tracks_to_mot",
    "video_to_recording",
    "write_frames_recording",
]
