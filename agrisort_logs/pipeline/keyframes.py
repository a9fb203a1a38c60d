"""Loop closing's keyframes kept in a file of the run's staging folder, not in memory.

A keyframe's features and thumbnail (about 24 KB) are read back only when a frame is registered against
it, a few times a minute, so :class:`SpooledKeyframes` appends them to a spool file and keeps only where
each one is: about 1 KB a keyframe in memory (its pose and place included) instead of 24 KB. At the
tracker's cap of 4000 keyframes, 97 MB of memory become 97 MB or more of scratch file (a keyframe
dropped by the cap keeps its bytes in the file), which goes with the staging folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np

from tracker import KeyframeData

__all__ = ["SpooledKeyframes"]


class SpooledKeyframes:
    """A :class:`tracker.KeyframeStore` in a spool file (created here; removed by :meth:`close`).

    Args:
        path: The spool file, in a scratch folder.

    Raises:
        OSError: The file cannot be created, written or read.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO | None = path.open("w+b")
        self._end = 0
        # handle -> (offset, feature count, descriptor width, thumbnail bytes)
        self._where: dict[int, tuple[int, int, int, int]] = {}
        self._next = 0

    def _file(self) -> BinaryIO:
        if self._fh is None:
            raise ValueError(f"{self.path}: the keyframe spool is closed")
        return self._fh

    def put(self, data: KeyframeData) -> int:
        """Append one keyframe's data; returns its handle."""
        fh = self._file()
        points = np.ascontiguousarray(data.points, np.float32).reshape(-1, 2)
        desc = np.ascontiguousarray(data.descriptors, np.uint8)
        desc = desc.reshape(len(points), -1) if len(points) else desc.reshape(0, 32)
        thumb = np.ascontiguousarray(data.thumb, np.uint8).reshape(-1)
        fh.seek(self._end)
        for part in (points, desc, thumb):
            fh.write(part.tobytes())
        handle = self._next
        self._next += 1
        self._where[handle] = (self._end, len(points), desc.shape[1], len(thumb))
        self._end += points.nbytes + desc.nbytes + thumb.nbytes
        return handle

    def get(self, handle: int) -> KeyframeData:
        """Read one keyframe's data back."""
        offset, n, width, n_thumb = self._where[handle]
        fh = self._file()
        fh.seek(offset)
        raw = fh.read(8 * n + n * width + n_thumb)
        if len(raw) != 8 * n + n * width + n_thumb:
            raise OSError(f"{self.path}: the keyframe spool is shorter than written")
        points = np.frombuffer(raw, np.float32, 2 * n, 0).reshape(n, 2)
        desc = np.frombuffer(raw, np.uint8, n * width, 8 * n).reshape(n, width)
        thumb = np.frombuffer(raw, np.uint8, n_thumb, 8 * n + n * width)
        return KeyframeData(points, desc, thumb)

    def discard(self, handle: int) -> None:
        """Forget one keyframe (its bytes stay in the file until :meth:`clear` or :meth:`close`)."""
        self._where.pop(handle, None)

    def clear(self) -> None:
        """Forget every keyframe and empty the file."""
        self._where.clear()
        if self._fh is not None:
            self._fh.seek(0)
            self._fh.truncate()
        self._end = 0

    @property
    def nbytes(self) -> int:
        """Keyframe data held in memory: none (the file's size is :attr:`file_bytes`)."""
        return 0

    @property
    def file_bytes(self) -> int:
        """Bytes written to the spool file."""
        return self._end

    def close(self) -> None:
        """Close and remove the spool file."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.path.unlink(missing_ok=True)
