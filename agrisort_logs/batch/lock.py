"""One batch at a time per output folder: an exclusive lock on ``OUT/.batch/lock`` while a batch runs.

Two batches into one OUT would each merge folders the other one is replacing, with settings that one of
them was not processed with; the second one is refused at once instead (exit code 2), naming the first
one's process. The lock is the kernel's (``flock``): it goes with the process that holds it, so a batch
that is killed leaves nothing to remove by hand, and the file itself stays.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from pathlib import Path
from types import TracebackType

from agrisort_logs.batch.errors import OutputBusyError
from agrisort_logs.batch.fingerprint import STATE_DIR

__all__ = ["LOCK_FILE", "OutputLock"]

LOCK_FILE = "lock"
"""The lock's file, in ``OUT/.batch``."""


class OutputLock:
    """The exclusive lock of a batch's output folder (a context manager).

    Args:
        out: The output folder (it exists).
    """

    def __init__(self, out: Path) -> None:
        self.out = out
        self.path = out / STATE_DIR / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or fail at once.

        Raises:
            OutputBusyError: Another batch holds it, or the lock file cannot be made.
        """
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise OutputBusyError(
                f"--out {self.out}: cannot make its lock file {self.path} ({err.strerror or err})"
            ) from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = _holder(fd)
            os.close(fd)
            raise OutputBusyError(
                f"--out {self.out}: another batch is writing into this folder{holder}; "
                "wait for it to end, or give another --out"
            ) from err
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        """Let go of the lock (the file stays)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> OutputLock:
        self.acquire()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


def _holder(fd: int) -> str:
    """`` (process PID on HOST)`` from the lock file, or "" when it says nothing usable."""
    try:
        words = os.pread(fd, 200, 0).decode("ascii", "replace").split()
    except OSError:
        return ""
    if len(words) >= 2 and words[0].isdigit():
        return f" (process {words[0]} on {words[1][:64]})"
    return ""
