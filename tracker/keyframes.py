"""Where loop closing keeps its keyframes' image data: in memory, or wherever a caller's store puts it.

A keyframe's ORB features and JPEG thumbnail (about 24 KB) are needed only when a frame is registered
against it, a few times a minute; its pose and centre, which say when that is, stay in the
:class:`tracker.loops.LoopCloser`. :class:`MemoryKeyframes` keeps the data in memory; a caller with a
scratch folder (``agrisort-logs process`` has its staging folder) gives a store that keeps it in a file, so
that a walk's memory does not grow with its keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["KeyframeData", "KeyframeStore", "MemoryKeyframes"]


@dataclass(frozen=True)
class KeyframeData:
    """What a keyframe holds of its image: needed only when a frame is registered against it.

    Attributes:
        points: (N, 2) float32 feature positions, full-resolution pixels.
        descriptors: (N, 32) uint8 ORB descriptors.
        thumb: The grey image the features were found on, as JPEG bytes (empty without refinement).
    """

    points: NDArray[np.float32]
    descriptors: NDArray[np.uint8]
    thumb: NDArray[np.uint8]

    @property
    def nbytes(self) -> int:
        """Bytes of its arrays."""
        return int(self.points.nbytes + self.descriptors.nbytes + self.thumb.nbytes)


class KeyframeStore(Protocol):
    """Where a :class:`LoopCloser` keeps its keyframes' image data (about 24 KB each).

    :class:`MemoryKeyframes` keeps them in memory; a caller with a scratch folder may keep them in a
    file instead, so that the memory a walk needs does not grow with its keyframes.
    """

    def put(self, data: KeyframeData) -> int:
        """Keep one keyframe's data; returns its handle."""
        ...

    def get(self, handle: int) -> KeyframeData:
        """The data kept under a handle."""
        ...

    def discard(self, handle: int) -> None:
        """Forget one keyframe's data (its handle is not used again)."""
        ...

    def clear(self) -> None:
        """Forget every keyframe's data."""
        ...

    @property
    def nbytes(self) -> int:
        """Bytes of keyframe data held in memory."""
        ...


class MemoryKeyframes:
    """Keyframe data in memory (the default :class:`KeyframeStore`)."""

    def __init__(self) -> None:
        self._data: dict[int, KeyframeData] = {}
        self._next = 0

    def put(self, data: KeyframeData) -> int:
        """Keep one keyframe's data; returns its handle."""
        handle = self._next
        self._next += 1
        self._data[handle] = data
        return handle

    def get(self, handle: int) -> KeyframeData:
        """The data kept under a handle."""
        return self._data[handle]

    def discard(self, handle: int) -> None:
        """Forget one keyframe's data."""
        self._data.pop(handle, None)

    def clear(self) -> None:
        """Forget every keyframe's data."""
        self._data.clear()

    @property
    def nbytes(self) -> int:
        """Bytes of the keyframes' arrays."""
        return sum(d.nbytes for d in self._data.values())
