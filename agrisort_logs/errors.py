"""Exception classes raised by agrisort_logs.

Every error the package raises on purpose derives from :class:`AgrisortLogsError`, so a caller (the CLI)
can catch that one class and print its one-line message.
"""

__all__ = [
    "AgrisortLogsError",
    "DetectionFileError",
    "EncodingError",
    "EvaluationError",
    "FrameError",
    "MessageError",
    "OutputConflictError",
    "OutputError",
    "RecordingError",
    "SequenceError",
    "TopicError",
    "UsageError",
]


class AgrisortLogsError(Exception):
    """Base class of all errors raised on purpose by agrisort_logs."""


class EvaluationError(AgrisortLogsError):
    """Ground truth or tracker results cannot be scored (missing, malformed or inconsistent files)."""


class UsageError(AgrisortLogsError):
    """A command-line flag or argument is wrong."""


class SequenceError(AgrisortLogsError):
    """A MOT-format sequence folder is missing a file or has a malformed one."""


class DetectionFileError(AgrisortLogsError):
    """A detection file (MOT det.txt) cannot be read."""


class OutputError(AgrisortLogsError):
    """An output file cannot be written."""


class OutputConflictError(OutputError):
    """An output folder holds the outputs of another recording, which are kept."""


class RecordingError(AgrisortLogsError):
    """A recording (MCAP file, ROS 2 bag folder or ROS 1 bag) is missing, unreadable or malformed."""


class TopicError(AgrisortLogsError):
    """A topic asked for is not in the recording, or no suitable topic can be found."""


class EncodingError(AgrisortLogsError):
    """An image topic uses an encoding or format this tool cannot decode."""


class FrameError(AgrisortLogsError):
    """One frame cannot be decoded (corrupt data); the run skips it and counts it."""


class MessageError(AgrisortLogsError):
    """A message cannot be deserialised or serialised with the known message definitions."""
