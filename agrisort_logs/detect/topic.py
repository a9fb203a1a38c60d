"""Detections from a Detection2DArray topic of the recording, paired with the images by header stamp."""

from __future__ import annotations

from agrisort_logs.detect.base import DetectionKind, Detections, DetectionSource, Frame

__all__ = ["TopicDetections"]


class TopicDetections(DetectionSource):
    """A camera's detections from a topic: each frame takes the message with its exact header stamp.

    A frame whose message never arrives (a later stamp arrived, ``max_pending`` frames or
    ``max_pending_bytes`` wait, or the recording ended) is handed back with none and counted.

    Args:
        topic: The detections topic's name.
        topic_ids: The recording's topic ids with that name.
        max_pending: Frames held at most while waiting.
        max_pending_bytes: Bytes of image data held at most while waiting.
    """

    kind: DetectionKind = "topic"

    def __init__(
        self, topic: str, topic_ids: frozenset[int], max_pending: int = 64, max_pending_bytes: int = 64 << 20
    ) -> None:
        super().__init__(max_pending, max_pending_bytes)
        self.topic = topic
        self.topic_ids = topic_ids
        self._by_stamp: dict[int, Detections] = {}
        self._latest = -1

    @property
    def description(self) -> str:
        """``topic <name>``."""
        return f"topic {self.topic}"

    def push_detections(self, stamp_ns: int, detections: Detections) -> None:
        """Keep a message until its frame is settled (stamps that match no image: the newest are kept)."""
        self._by_stamp[stamp_ns] = detections
        self._latest = max(self._latest, stamp_ns)
        while len(self._by_stamp) > 4 * self.max_pending:
            del self._by_stamp[min(self._by_stamp)]

    def ready(self, final: bool) -> list[Frame]:
        """Frames whose message arrived, or can no longer arrive, in order."""
        out = []
        while self.pending:
            f = self.pending[0]
            hit = self._by_stamp.pop(f.stamp_ns, None)
            if hit is not None:
                f.detections = hit
            elif not (
                final
                or self._latest > f.stamp_ns
                or len(self.pending) > self.max_pending
                or self.pending_bytes > self.max_pending_bytes
            ):
                break
            else:
                self.frames_without_detections += 1
            out.append(self._pop())
        if out and self._by_stamp:
            last = out[-1].stamp_ns
            for s in [s for s in self._by_stamp if s <= last]:
                del self._by_stamp[s]
        return out
