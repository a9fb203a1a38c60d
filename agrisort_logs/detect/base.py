"""The detection stage's interface: each frame of one camera gets its detections, in frame order."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.recording.images import ImageMessage

__all__ = ["DetectionKind", "DetectionSource", "Detections", "Frame"]

DetectionKind = Literal["topic", "file", "model"]
"""Where a camera's detections come from: a Detection2DArray topic of the recording, a MOT det.txt, or a
model the tool runs."""


@dataclass(frozen=True)
class Detections:
    """The detections of one frame.

    Attributes:
        boxes: (N, 4) [x1, y1, x2, y2] in full-resolution pixels.
        scores: (N,) scores.
        class_ids: N class ids (may be empty: every detection is then a "grape").
    """

    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    class_ids: list[str] = field(default_factory=list)

    @staticmethod
    def empty() -> Detections:
        """No detections."""
        return Detections(np.zeros((0, 4)), np.zeros(0), [])


@dataclass
class Frame:
    """One image of a camera on its way through the pipeline.

    Attributes:
        index: 0-based index in the camera's image order.
        log_time: The image message's log time (ns).
        stamp_ns: Its header stamp (the log time where the stamp is 0).
        frame_id: Its header frame id.
        image: The image message, still encoded.
        detections: Its detections, once the source has settled them.
    """

    index: int
    log_time: int
    stamp_ns: int
    frame_id: str
    image: ImageMessage
    detections: Detections = field(default_factory=Detections.empty)


class DetectionSource(ABC):
    """Gives each frame of one camera its detections, frames held (encoded) until theirs are settled.

    Push frames with :meth:`push_frame` (and, for a topic, detection messages with
    :meth:`push_detections`) in log-time order; :meth:`ready` hands back the frames whose detections are
    settled, in frame order. At most ``max_pending`` frames or ``max_pending_bytes`` of image data wait.

    Args:
        max_pending: Frames held at most while waiting for their detections.
        max_pending_bytes: Bytes of image data held at most while waiting (raw images are big).

    Attributes:
        kind: Where the detections come from.
        description: What ``summary.json`` says of the source (``topic /x`` or ``file /y/det.txt``).
        topic_ids: The recording's topic ids that carry this source's messages (empty for a file).
        frames_without_detections: Frames handed back without any detections message.
    """

    kind: DetectionKind

    def __init__(self, max_pending: int = 64, max_pending_bytes: int = 64 << 20) -> None:
        self.max_pending = max_pending
        self.max_pending_bytes = max_pending_bytes
        self.pending: deque[Frame] = deque()
        self.pending_bytes = 0
        self.topic_ids: frozenset[int] = frozenset()
        self.frames_without_detections = 0
        self.dropped: dict[str, int] = {}
        """Detections dropped before any frame (a det.txt's unusable rows), by reason."""

    @property
    @abstractmethod
    def description(self) -> str:
        """What the summary says of the source."""

    def push_frame(self, frame: Frame) -> None:
        """Hold a new frame until its detections are settled."""
        self.pending.append(frame)
        self.pending_bytes += len(frame.image.data)

    def push_detections(self, stamp_ns: int, detections: Detections, log_time: int) -> None:  # noqa: B027
        """Take one detections message: its header stamp (0: unstamped) and log time (a file ignores it)."""

    def _pop(self) -> Frame:
        frame = self.pending.popleft()
        self.pending_bytes -= len(frame.image.data)
        return frame

    @abstractmethod
    def ready(self, final: bool) -> list[Frame]:
        """The frames whose detections are settled, in order (``final``: the recording has ended)."""

    def pairing(self) -> dict[str, Any]:
        """How frames were given their detections, for ``summary.json``."""
        return {"method": self.kind}

    def finish(self, frames: int) -> list[str]:
        """Warnings about the whole recording's pairing, once it has ended with ``frames`` images."""
        return []
