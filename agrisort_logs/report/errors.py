"""Exception classes of the report, each derived from agrisort_logs.errors.AgrisortLogsError."""

from __future__ import annotations

from agrisort_logs.errors import AgrisortLogsError

__all__ = ["NotebookExtraError", "NotebookRunError", "ProcessedFolderError", "ReportError"]


class ReportError(AgrisortLogsError):
    """Base class of the errors of the yield report."""


class NotebookExtraError(ReportError):
    """The ``notebook`` extra (matplotlib, pandas, nbclient, ipykernel, ...) is not installed."""


class ProcessedFolderError(ReportError):
    """The folder to report on is missing, not processed, or lacks a table the report reads."""


class NotebookRunError(ReportError):
    """The report notebook stopped: a cell raised, timed out, or its kernel died or did not start."""
