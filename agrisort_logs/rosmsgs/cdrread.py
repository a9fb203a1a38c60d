"""A ``vision_msgs/msg/Detection2DArray`` (4.x, little-endian CDR) read straight from its bytes.

rosbags builds a dataclass per detection, hypothesis, pose and box (about 0.4 ms for twenty detections);
``process`` needs only each detection's box, best score, class and id, which this reads with a few
``struct`` calls. It is as strict as rosbags' deserialiser (string lengths and terminators, UTF-8,
sequence lengths against what is left and the store's longest sequence, the bytes left at the end): on
anything it does not take, it returns None and the caller deserialises with rosbags as before, so that a
malformed message is refused with rosbags' own words. ``tests/rosmsgs/test_cdrread.py`` checks it
against rosbags and :func:`agrisort_logs.rosmsgs.detections.decode_detections`.
"""

from __future__ import annotations

import struct

import numpy as np

from agrisort_logs.rosmsgs.detections import DetectionsMessage, best_of
from tracker.boxes import cxcywh_to_xyxy

__all__ = ["read_detections"]

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_HYPOTHESIS_REST = struct.Struct("<d")
_BOX = struct.Struct("<5d")  # centre x, y, theta, size x, size y
_POSE_BYTES = 43 * 8  # position, orientation, covariance[36]


class _RefusedError(Exception):
    """Something rosbags would refuse (or that this reader does not take)."""


class _Reader:
    def __init__(self, data: memoryview, max_sequence: int) -> None:
        self.data = data
        self.pos = 0
        self.max_sequence = max_sequence

    def align(self, n: int) -> None:
        self.pos = (self.pos + n - 1) & -n

    def u32(self) -> int:
        self.align(4)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return int(v)

    def count(self) -> int:
        """A sequence's length (of structs: at least one byte each, as rosbags checks)."""
        n = self.u32()
        if self.pos + n > len(self.data) or n > self.max_sequence:
            raise _RefusedError
        return n

    def time(self) -> int:
        self.align(4)
        sec, nanosec = _TIME.unpack_from(self.data, self.pos)
        self.pos += 8
        return int(sec) * 1_000_000_000 + int(nanosec)

    def string(self) -> str:
        size = self.u32()
        end = self.pos + size
        if size < 1 or end > len(self.data) or self.data[end - 1] != 0:
            raise _RefusedError
        text = bytes(self.data[self.pos : end - 1]).decode()
        self.pos = end
        return text

    def f64(self, s: struct.Struct) -> tuple[float, ...]:
        self.align(8)
        values = s.unpack_from(self.data, self.pos)
        self.pos += s.size
        return tuple(float(v) for v in values)

    def skip_f64(self, size: int) -> None:
        self.align(8)
        if self.pos + size > len(self.data):
            raise _RefusedError
        self.pos += size


def read_detections(raw: bytes | memoryview, max_sequence: int) -> DetectionsMessage | None:
    """What :func:`~agrisort_logs.rosmsgs.detections.decode_detections` gives for the message, or None.

    Args:
        raw: The serialised message (CDR with its encapsulation header).
        max_sequence: The type store's longest sequence (``Typestore.max_sequence_length``).

    Returns:
        The detections; None where rosbags should read the message instead (not little-endian CDR, or
        bytes it would refuse).
    """
    view = memoryview(raw)
    if len(view) < 4 or bytes(view[:2]) != b"\x00\x01":
        return None
    r = _Reader(view[4:], max_sequence)
    try:
        stamp_ns = r.time()
        frame_id = r.string()
        n = r.count()
        centred = np.zeros((n, 4), dtype=np.float64)
        scores = np.ones(n, dtype=np.float64)
        class_ids: list[str] = []
        track_ids: list[str] = []
        for i in range(n):
            r.time()
            r.string()
            results = []
            for _ in range(r.count()):
                class_id = r.string()
                (score,) = r.f64(_HYPOTHESIS_REST)
                r.skip_f64(_POSE_BYTES)
                results.append((class_id, score))
            cx, cy, _theta, w, h = r.f64(_BOX)
            centred[i] = cx, cy, w, h
            class_id, scores[i] = best_of(results)
            class_ids.append(class_id)
            track_ids.append(r.string())
    except (_RefusedError, struct.error, UnicodeDecodeError):
        return None
    if r.pos + 4 + 3 < len(view):  # rosbags: "CDR message size mismatch"
        return None
    with np.errstate(invalid="ignore", over="ignore"):
        boxes = cxcywh_to_xyxy(centred)
    return DetectionsMessage(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        boxes=boxes,
        scores=scores,
        class_ids=class_ids,
        track_ids=track_ids,
    )
