"""Exception classes of ``agrisort-logs batch``, each derived from agrisort_logs.errors.AgrisortLogsError."""

from __future__ import annotations

from agrisort_logs.errors import AgrisortLogsError, UsageError

__all__ = [
    "BatchError",
    "BatchInputError",
    "EngineError",
    "EngineUnavailableError",
    "ManifestError",
    "OutputBusyError",
]


class BatchError(AgrisortLogsError):
    """Base class of the batch's own errors."""


class BatchInputError(BatchError, UsageError):
    """An INPUT is missing, is not a recording, a folder of them or a manifest, or holds no recording."""


class ManifestError(BatchInputError):
    """A manifest (CSV or YAML) cannot be read, or a line of it is malformed."""


class OutputBusyError(BatchInputError):
    """Another batch is writing into the same output folder (it holds the folder's lock)."""


class EngineError(BatchError):
    """An engine cannot start (a Ray cluster cannot be started or joined) or stopped working."""


class EngineUnavailableError(EngineError, UsageError):
    """The engine asked for is not installed (``pip install 'agrisort-logs[ray]'``) or not known."""
