"""The detection stage on its own: frames in, frames with their detections out, in order."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.detect import Detections, FileDetections, Frame, TopicDetections
from agrisort_logs.errors import DetectionFileError
from agrisort_logs.recording import ImageMessage


def _frame(index: int, stamp: int, size: int = 10) -> Frame:
    img = ImageMessage(compressed=True, encoding="jpeg", data=b"\0" * size, stamp_ns=stamp, frame_id="cam")
    return Frame(index, stamp, stamp, "cam", img)


def _dets(x: float) -> Detections:
    return Detections(np.array([[x, 0.0, x + 1.0, 1.0]]), np.array([0.9]), ["grape"])


# each event: ("frame", stamp) or ("dets", stamp) or ("end", 0); expected: the frames handed back after
# each event as (index, box x1 or None for no detections)
CASES = [
    pytest.param(
        [("frame", 100), ("dets", 100)],
        [[], [(0, 100.0)]],
        id="detections-after-their-image",
    ),
    pytest.param(
        [("dets", 100), ("frame", 100)],
        [[], [(0, 100.0)]],
        id="detections-before-their-image",
    ),
    pytest.param(
        [("frame", 100), ("frame", 200), ("dets", 200)],
        [[], [], [(0, None), (1, 200.0)]],
        id="a-later-stamp-settles-a-frame-without-detections",
    ),
    pytest.param(
        [("frame", 100), ("end", 0)],
        [[], [(0, None)]],
        id="the-end-settles-every-frame",
    ),
    pytest.param(
        [("frame", 100), ("frame", 200), ("frame", 300)],
        [[], [], [(0, None)]],
        id="more-than-max-pending-frames-wait",
    ),
    pytest.param(
        [("dets", 50), ("frame", 100), ("dets", 100)],
        [[], [], [(0, 100.0)]],
        id="an-unmatched-older-stamp-is-not-paired",
    ),
]


@pytest.mark.parametrize(("events", "expected"), CASES)
def test_topic_pairing(events: list[tuple[str, int]], expected: list[list[tuple[int, float | None]]]) -> None:
    src = TopicDetections("/det", frozenset({3}), max_pending=2)
    index = 0
    got: list[list[tuple[int, float | None]]] = []
    for kind, stamp in events:
        final = False
        if kind == "frame":
            src.push_frame(_frame(index, stamp))
            index += 1
        elif kind == "dets":
            src.push_detections(stamp, _dets(float(stamp)))
        else:
            final = True
        out = src.ready(final)
        got.append(
            [(f.index, float(f.detections.boxes[0, 0]) if len(f.detections.scores) else None) for f in out]
        )
    assert got == expected
    handed = [i for step in got for i, _ in step]
    assert handed == sorted(handed)  # frame order never changes
    assert src.frames_without_detections == sum(1 for step in got for _, x in step if x is None)
    assert src.description == "topic /det" and src.topic_ids == frozenset({3}) and src.kind == "topic"


def test_topic_pairing_bounds_the_bytes_held() -> None:
    src = TopicDetections("/det", frozenset({1}), max_pending=100, max_pending_bytes=25)
    src.push_frame(_frame(0, 100, size=10))
    src.push_frame(_frame(1, 200, size=10))
    assert src.ready(False) == [] and src.pending_bytes == 20
    src.push_frame(_frame(2, 300, size=10))
    out = src.ready(False)
    assert [f.index for f in out] == [0] and src.pending_bytes == 20


def test_file_detections_by_frame_number(tmp_path: Path) -> None:
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,20,30,40,0.9,-1,-1,-1\n3,-1,1,2,3,4,0.5,-1,-1,-1\n3,-1,5,5,5,5,0.6,-1,-1,-1\n")
    src = FileDetections(det)
    for k in range(3):
        src.push_frame(_frame(k, 100 * k))
    out = src.ready(False)
    assert [f.index for f in out] == [0, 1, 2] and src.pending_bytes == 0
    np.testing.assert_allclose(out[0].detections.boxes, [[10, 20, 40, 60]])
    assert len(out[1].detections.scores) == 0
    assert out[2].detections.scores.tolist() == [0.5, 0.6] and out[2].detections.class_ids == ["grape"] * 2
    assert src.description == f"file {det}" and src.kind == "file" and not src.topic_ids


def test_file_detections_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DetectionFileError, match="not found"):
        FileDetections(tmp_path / "none.txt")
