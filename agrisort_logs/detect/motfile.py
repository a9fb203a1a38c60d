"""Detections from a MOT det.txt: frame k of the file is the k-th image of the camera (from 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from agrisort_logs.detect.base import DetectionKind, Detections, DetectionSource, Frame
from agrisort_logs.mot import read_detections

__all__ = ["FileDetections"]


class FileDetections(DetectionSource):
    """A camera's detections from a MOT det.txt, read whole when the source is made.

    Args:
        path: The det.txt.
        max_pending: Frames held at most (a file's frames never wait).
        max_pending_bytes: Bytes of image data held at most.

    Raises:
        DetectionFileError: The file is missing or malformed.
    """

    kind: DetectionKind = "file"

    def __init__(self, path: Path, max_pending: int = 64, max_pending_bytes: int = 64 << 20) -> None:
        super().__init__(max_pending, max_pending_bytes)
        self.path = path
        self._frames = read_detections(path, dropped=self.dropped)

    @property
    def description(self) -> str:
        """``file <path>``."""
        return f"file {self.path}"

    def push_frame(self, frame: Frame) -> None:
        """Give the frame the file's boxes for its index (class "grape")."""
        fd = self._frames.get(frame.index + 1)
        if fd is not None:
            frame.detections = Detections(fd.boxes, fd.scores, ["grape"] * len(fd.scores))
        super().push_frame(frame)

    def ready(self, final: bool) -> list[Frame]:
        """Every held frame: a file's detections are known up front."""
        return [self._pop() for _ in range(len(self.pending))]

    def pairing(self) -> dict[str, Any]:
        """Frame k of the file is the k-th image."""
        return {"method": "file frame number", "file_frames": len(self._frames)}

    def finish(self, frames: int) -> list[str]:
        """A warning when the file has detections for frames the recording does not have."""
        beyond = [k for k in self._frames if k > frames]
        if not beyond:
            return []
        n = sum(len(self._frames[k].scores) for k in beyond)
        return [
            f"{self.path}: {n} detections of {len(beyond)} frames beyond the recording's {frames} images "
            f"(frames {min(beyond)} to {max(beyond)}) were not used; is it the det.txt of this recording?"
        ]
