"""Temporary output files that become their final name only when complete."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from agrisort_logs.errors import OutputError

__all__ = ["temp_beside"]


def temp_beside(path: Path) -> Path:
    """Create an empty hidden temporary file next to ``path``, with the permissions a new file would get.

    Write to it, then ``os.replace`` it onto ``path``: readers see the whole file or none.

    Raises:
        OutputError: The folder cannot be created or written.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise OutputError(f"{path}: cannot write here ({err.strerror}); check the output folder") from err
    os.close(fd)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    return Path(tmp)
