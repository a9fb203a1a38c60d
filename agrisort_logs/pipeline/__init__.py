"""The jobs: ``process`` (recordings through the stages), ``track`` (MOT sequences) and the demo."""

from agrisort_logs.pipeline.process import CameraSummary, ProcessOptions, ProcessSummary, process_recording
from agrisort_logs.pipeline.sequence import SequenceRun, track_sequence, tracks_to_rows

__all__ = [
    "CameraSummary",
    "ProcessOptions",
    "ProcessSummary",
    "SequenceRun",
    "process_recording",
    "track_sequence",
    "tracks_to_rows",
]
