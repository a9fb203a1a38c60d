"""Reading recordings: MCAP files, ROS 2 bags (MCAP or SQLite) and ROS 1 bags, and what their messages hold.

The stage before tracking: :func:`open_recording` gives a :class:`Recording` of raw messages in log-time
order; :class:`MessageDecoder` deserialises them; :func:`image_message` and :func:`decode_image` turn image
messages into frames; :func:`pick_cameras` and :func:`detection_topics` choose what to track;
:func:`inspect_recording` describes a recording.
"""

from agrisort_logs.recording.imagedecode import decode_image
from agrisort_logs.recording.images import DecodedFrame, ImageKind, ImageMessage, image_message
from agrisort_logs.recording.inspection import InspectReport, inspect_recording
from agrisort_logs.recording.mcap.recording import McapRecording
from agrisort_logs.recording.messages import MessageDecoder
from agrisort_logs.recording.model import (
    Attachment,
    Damage,
    RawMessage,
    Recording,
    RecordingKind,
    TopicInfo,
    normalise_type,
)
from agrisort_logs.recording.opening import open_recording, recording_stem
from agrisort_logs.recording.ros1bag import Ros1BagRecording
from agrisort_logs.recording.sqlite import Db3Recording
from agrisort_logs.recording.topics import CameraTopic, detection_topics, find_cameras, pick_cameras

__all__ = [
    "Attachment",
    "CameraTopic",
    "Damage",
    "Db3Recording",
    "DecodedFrame",
    "ImageKind",
    "ImageMessage",
    "InspectReport",
    "McapRecording",
    "MessageDecoder",
    "RawMessage",
    "Recording",
    "RecordingKind",
    "Ros1BagRecording",
    "TopicInfo",
    "decode_image",
    "detection_topics",
    "find_cameras",
    "image_message",
    "inspect_recording",
    "normalise_type",
    "open_recording",
    "pick_cameras",
    "recording_stem",
]
