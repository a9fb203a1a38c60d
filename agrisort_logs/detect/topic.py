"""Detections from a Detection2DArray topic of the recording, paired with the images by header stamp.

Each frame takes the detections message whose header stamp is nearest its own, within a tolerance well
under one frame interval (a detector that copies the image's stamp lands within it; one that stamps with
its own clock, or a stamp rounded to microseconds, is caught by it up to the tolerance). Messages with a
zero stamp (unstamped) are paired in order: the oldest image waiting that was logged before the message.
A frame whose detections can no longer arrive is handed on without any and counted; when most frames of
a camera end up so, :meth:`TopicDetections.finish` says so loudly, with the stamp offsets it saw.
"""

from __future__ import annotations

from collections import deque
from statistics import median
from typing import Any

from agrisort_logs.detect.base import DetectionKind, Detections, DetectionSource, Frame

__all__ = ["DEFAULT_TOLERANCE_NS", "TopicDetections"]

DEFAULT_TOLERANCE_NS = 1_000_000
"""Default pairing tolerance, 1 ms: well under one frame interval (11 ms at 90 frames/s), and under the
offset of two unsynchronised cameras' frames, so that a camera never takes another camera's detections;
it absorbs stamps rounded or re-stamped to the microsecond."""

_RECENT = 256
"""Settled frame stamps kept to measure how far an unmatched message was from any image."""


class TopicDetections(DetectionSource):
    """A camera's detections from a topic, paired with its images by the nearest header stamp.

    A frame is settled when its message arrives; or when a message stamped more than ``tolerance_ns``
    after it arrived after the frame (the detector has passed it, even across a backward clock jump);
    or when ``max_pending`` frames or ``max_pending_bytes`` wait; or when the recording ends.

    Args:
        topic: The detections topic's name.
        topic_ids: The recording's topic ids with that name.
        tolerance_ns: Largest stamp difference between an image and its detections message.
        max_pending: Frames held at most while waiting.
        max_pending_bytes: Bytes of image data held at most while waiting.
    """

    kind: DetectionKind = "topic"

    def __init__(
        self,
        topic: str,
        topic_ids: frozenset[int],
        tolerance_ns: int = DEFAULT_TOLERANCE_NS,
        max_pending: int = 64,
        max_pending_bytes: int = 64 << 20,
    ) -> None:
        super().__init__(max_pending, max_pending_bytes)
        self.topic = topic
        self.topic_ids = topic_ids
        self.tolerance_ns = tolerance_ns
        self._stamped: list[tuple[int, Detections]] = []  # messages not yet paired, in arrival order
        self._unstamped: deque[tuple[int, Detections]] = deque()  # (log time, detections)
        self._passed: set[int] = set()  # indexes of waiting frames a later-stamped message came after
        self._recent: deque[int] = deque(maxlen=_RECENT)
        self.messages = 0
        self.paired_by_stamp = 0
        self.paired_by_order = 0
        self.unmatched = 0
        self._offsets: list[int] = []  # signed ns from an unmatched message to the nearest image

    @property
    def description(self) -> str:
        """``topic <name>``."""
        return f"topic {self.topic}"

    def push_detections(self, stamp_ns: int, detections: Detections, log_time: int) -> None:
        """Keep a message until its frame is settled (stamp 0: paired in order)."""
        self.messages += 1
        if stamp_ns == 0:
            self._unstamped.append((log_time, detections))
            return
        self._stamped.append((stamp_ns, detections))
        for f in self.pending:
            if stamp_ns > f.stamp_ns + self.tolerance_ns:
                self._passed.add(f.index)
        while len(self._stamped) > 4 * self.max_pending:  # messages that match no image: oldest go
            self._drop(self._stamped.pop(0)[0])

    def _drop(self, stamp_ns: int) -> None:
        self.unmatched += 1
        stamps = [*self._recent, *(f.stamp_ns for f in self.pending)]
        if stamps and len(self._offsets) < 10_000:
            self._offsets.append(min((stamp_ns - s for s in stamps), key=abs))

    def _nearest(self, frame: Frame, following: Frame | None) -> int:
        """Index in ``_stamped`` of the message nearest ``frame`` within the tolerance, or -1.

        A message nearer the following frame is left for it.
        """
        best, best_d = -1, self.tolerance_ns + 1
        for i, (stamp, _) in enumerate(self._stamped):
            d = abs(stamp - frame.stamp_ns)
            if d < best_d and (following is None or d <= abs(stamp - following.stamp_ns)):
                best, best_d = i, d
        return best

    def _take(self, frame: Frame) -> Detections | None:
        following = self.pending[1] if len(self.pending) > 1 else None
        i = self._nearest(frame, following)
        if i >= 0:
            self.paired_by_stamp += 1
            return self._stamped.pop(i)[1]
        while self._unstamped and self._unstamped[0][0] < frame.log_time:
            self._unstamped.popleft()  # logged before this image: it belonged to a frame already settled
            self.unmatched += 1
        if self._unstamped:
            self.paired_by_order += 1
            return self._unstamped.popleft()[1]
        return None

    def ready(self, final: bool) -> list[Frame]:
        """Frames whose message arrived, or can no longer arrive, in order."""
        out = []
        while self.pending:
            f = self.pending[0]
            hit = self._take(f)
            if hit is not None:
                f.detections = hit
            elif not (
                final
                or f.index in self._passed
                or len(self.pending) > self.max_pending
                or self.pending_bytes > self.max_pending_bytes
            ):
                break
            else:
                self.frames_without_detections += 1
            out.append(self._pop())
            self._passed.discard(f.index)
            self._recent.append(f.stamp_ns)
        if out and self._stamped:
            last = out[-1].stamp_ns
            keep = []
            for stamp, d in self._stamped:  # too old for any frame still to come
                if stamp <= last + self.tolerance_ns and not self._near_pending(stamp):
                    self._drop(stamp)
                else:
                    keep.append((stamp, d))
            self._stamped = keep
        if final:
            for stamp, _ in self._stamped:
                self._drop(stamp)
            self._stamped = []
            self.unmatched += len(self._unstamped)
            self._unstamped.clear()
        return out

    def _near_pending(self, stamp: int) -> bool:
        return any(abs(stamp - f.stamp_ns) <= self.tolerance_ns for f in self.pending)

    def pairing(self) -> dict[str, Any]:
        """Method, tolerance and counts, for ``summary.json``."""
        by = [m for m, n in (("stamp", self.paired_by_stamp), ("order", self.paired_by_order)) if n]
        return {
            "method": "+".join(by) or "none",
            "tolerance_ms": self.tolerance_ns / 1e6,
            "messages": self.messages,
            "frames_paired_by_stamp": self.paired_by_stamp,
            "frames_paired_by_order": self.paired_by_order,
            "messages_unmatched": self.unmatched,
            "unmatched_offset_ms_median": round(median(self._offsets) / 1e6, 3) if self._offsets else None,
        }

    def finish(self, frames: int) -> list[str]:
        """A loud warning when most frames got no detections although the topic had messages."""
        if frames == 0 or self.frames_without_detections * 2 <= frames:
            return []
        what = f"{self.frames_without_detections} of {frames} frames got no detections from {self.topic}"
        if self.messages == 0:
            return [f"{what}: the topic has no messages; check --detections-topic"]
        hint = ""
        if self._offsets:
            hint = (
                f" (its messages are stamped {median(self._offsets) / 1e6:+.3f} ms from the nearest image "
                f"at the median; the tolerance is {self.tolerance_ns / 1e6:g} ms)"
            )
        return [
            f"{what}, which has {self.messages} messages{hint}; the detections are not paired with the "
            "images: check that the detector copies the image's header stamp, or raise --pair-tolerance-ms"
        ]
