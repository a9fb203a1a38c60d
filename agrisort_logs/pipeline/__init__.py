"""The jobs: ``process`` (recordings through the stages), ``track`` (MOT sequences) and the demo.

:func:`read_frames` gives a recording's frames with their detections and decoded images.
"""

from agrisort_logs.pipeline.frames import CameraFrame, read_frames
from agrisort_logs.pipeline.process import CameraSummary, ProcessOptions, ProcessSummary, process_recording
from agrisort_logs.pipeline.sequence import SequenceRun, track_sequence, tracks_to_rows

__all__ = [
    "CameraFrame",
    "CameraSummary",
    "ProcessOptions",
    "ProcessSummary",
    "SequenceRun",
    "process_recording",
    "read_frames",
    "track_sequence",
    "tracks_to_rows",
]
