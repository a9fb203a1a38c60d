"""The tracker interface and the per-frame result."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from tracker.cmc_base import CameraMotion

__all__ = ["BackfilledBox", "MotionSource", "Tracker", "Tracks"]

MotionSource = Literal["estimate", "given", "fallback-identity", "fallback-last", "none"]
"""Where a frame's camera motion came from: estimated on the frame, given by the caller, the
identity or the last good estimate after a failed one, or none at all (no frame, no motion)."""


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
        motion_source: Where ``motion`` came from (see :data:`MotionSource`).
        backfill: Boxes of earlier frames of the tracks confirmed in this frame.
    """

    frame_index: int
    ids: NDArray[np.int64]
    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    coasting: NDArray[np.bool_]
    det_index: NDArray[np.int64]
    motion: CameraMotion
    motion_source: MotionSource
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
        image_size: tuple[int, int] | None = None,
    ) -> Tracks:
        """Advance by one frame and return the tracks in it.

        Args:
            boxes: (N, 4) detections [x1, y1, x2, y2] in pixels (N may be 0).
            scores: (N,) detection scores.
            frame: The image (BGR or grey uint8), for camera-motion estimation; optional.
            timestamp: The frame's time in seconds; optional.
            motion: A known previous->current 3x3 (or 2x3) camera transform; optional.
            image_size: (width, height) of the image the boxes refer to; optional.

        Returns:
            The tracks reported in this frame.
        """

    @abstractmethod
    def reset(self) -> None:
        """Forget every track and start IDs at 1 again."""
