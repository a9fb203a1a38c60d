"""The writers: annotated recordings (MCAP, ROS 1 bag, ROS 2 bag), Parquet tables, summary and layout.

``summary.json`` says what a run did; ``foxglove-layout.json`` shows the annotated recording in Foxglove.
"""

from agrisort_logs.write.annotated import AnnotatedWriter, BagWriter, McapWriter, RecordingWriter
from agrisort_logs.write.foxglove import foxglove_layout
from agrisort_logs.write.outputs import CameraTopics, RunOutputs
from agrisort_logs.write.rosbag2 import Rosbag2Writer
from agrisort_logs.write.summary import CameraSummary, ProcessSummary, write_summary
from agrisort_logs.write.tables import (
    DETECTIONS_SCHEMA,
    MOTION_SCHEMA,
    TRACKS_SCHEMA,
    TableWriter,
    TrackTables,
)

__all__ = [
    "DETECTIONS_SCHEMA",
    "MOTION_SCHEMA",
    "TRACKS_SCHEMA",
    "AnnotatedWriter",
    "BagWriter",
    "CameraSummary",
    "CameraTopics",
    "McapWriter",
    "ProcessSummary",
    "RecordingWriter",
    "Rosbag2Writer",
    "RunOutputs",
    "TableWriter",
    "TrackTables",
    "foxglove_layout",
    "write_summary",
]
