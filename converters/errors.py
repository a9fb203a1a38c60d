"""Exceptions raised by the converters package."""

from __future__ import annotations

from agrisort_logs.errors import AgrisortLogsError

__all__ = ["ConversionError"]


class ConversionError(AgrisortLogsError):
    """An input cannot be converted (missing, unreadable, or in an unknown layout).

    It derives from :class:`agrisort_logs.errors.AgrisortLogsError`, the one root the command line catches.
    """
