"""Reading recordings: MCAP files, ROS 2 bags (MCAP or SQLite) and ROS 1 bags, as raw messages."""

from agrisort_logs.recording.bags import RosbagsRecording
from agrisort_logs.recording.mcapfile import McapRecording
from agrisort_logs.recording.model import Attachment, Damage, RawMessage, Recording, TopicInfo, normalise_type
from agrisort_logs.recording.opening import open_recording, recording_stem
from agrisort_logs.recording.sqlite import Db3Recording

__all__ = [
    "Attachment",
    "Damage",
    "Db3Recording",
    "McapRecording",
    "RawMessage",
    "Recording",
    "RosbagsRecording",
    "TopicInfo",
    "normalise_type",
    "open_recording",
    "recording_stem",
]
