"""The tracker interface and the per-frame result."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracker.cmc import CameraMotion

__all__ = ["BackfilledBox", "Tracker", "Tracks"]


@dataclass(frozen=True)
class BackfilledBox:
    """A box of an earlier frame, reported once its track was confirmed.

    Attributes:
        frame_index: 0-based index of the frame the box belongs to.
        track_id: The track's ID.
        box: [x1, y1, x2, y2] in pixels.
        score: The detection's score.
    """

    frame_index: int
    track_id: int
    box: NDArray[np.float64]
    score: float


@dataclass(frozen=True)
class Tracks:
    """The tracks reported for one frame.

    Attributes:
        frame_index: 0-based index of the frame (the count of earlier ``update`` calls).
        ids: (M,) track IDs, starting at 1 for each tracker instance.
        boxes: (M, 4) [x1, y1, x2, y2] in pixels, clipped to the image when its size is known.
        scores: (M,) the matched detection's score, or the last one for a coasting track.
        coasting: (M,) True where the track was not matched in this frame and is carried
            by the camera motion alone.
        det_index: (M,) index of the matched detection in the input, -1 when coasting.
        motion: The camera motion applied to the tracks in this frame.
        motion_source: "estimate", "given", "fallback-identity", "fallback-last" or "none".
        backfill: Boxes of earlier frames of the tracks confirmed in this frame.
    """

    frame_index: int
    ids: NDArray[np.int64]
    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    coasting: NDArray[np.bool_]
    det_index: NDArray[np.int64]
    motion: CameraMotion
    motion_source: str
    backfill: list[BackfilledBox] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.ids.shape[0])


class Tracker(ABC):
    """A multi-object tracker fed one frame of detections at a time."""

    @abstractmethod
    def update(
        self,
        boxes: NDArray[np.float64],
        scores: NDArray[np.float64],
        frame: NDArray[np.uint8] | None = None,
        *,
        timestamp: float | None = None,
        motion: NDArray[np.float64] | None = None,
    ) -> Tracks:
        """Advance by one frame and return the tracks in it."""

    @abstractmethod
    def reset(self) -> None:
        """Forget every track and start IDs at 1 again."""
