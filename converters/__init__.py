"""Format conversions into and out of the layouts agrisort-logs reads."""

from converters.errors import ConversionError
from converters.images import IMAGE_SUFFIXES, images_to_mot
from converters.recording import RecordingInfo, sequence_to_recording, write_frames_recording

__all__ = [
    "IMAGE_SUFFIXES",
    "ConversionError",
    "RecordingInfo",
    "images_to_mot",
    "sequence_to_recording",
    "write_frames_recording",
]
