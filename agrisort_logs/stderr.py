"""Standard error is the whole process's: one lock for whoever writes to it or points it elsewhere.

The image decoders' complaints are read by pointing file descriptor 2 at a file while a C decoder runs
(:mod:`agrisort_logs.recording.imagedecode`). A warning logged by another thread meanwhile would land in
that file, between a decoder's message and its line end; :class:`LockedStderrHandler` waits instead.
"""

from __future__ import annotations

import logging
import threading

__all__ = ["STDERR_LOCK", "LockedStderrHandler"]

STDERR_LOCK = threading.Lock()
"""Held while file descriptor 2 points elsewhere, and while a log record is written to it."""


class LockedStderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """A :class:`logging.StreamHandler` that writes only while no decoder's output is being captured."""

    def emit(self, record: logging.LogRecord) -> None:
        """Write the record under :data:`STDERR_LOCK`."""
        with STDERR_LOCK:
            super().emit(record)
