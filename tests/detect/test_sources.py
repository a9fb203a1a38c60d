"""The detection stage on its own: frames in, frames with their detections out, in order."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.detect import Detections, FileDetections, Frame, TopicDetections
from agrisort_logs.errors import DetectionFileError
from agrisort_logs.recording import ImageMessage


def _frame(index: int, stamp: int, size: int = 10, log_time: int | None = None) -> Frame:
    img = ImageMessage(compressed=True, encoding="jpeg", data=b"\0" * size, stamp_ns=stamp, frame_id="cam")
    return Frame(index, stamp if log_time is None else log_time, stamp, "cam", img)


def _dets(x: float) -> Detections:
    return Detections(np.array([[x, 0.0, x + 1.0, 1.0]]), np.array([0.9]), ["grape"])


MS = 1_000_000

# each event: ("frame", stamp ms) or ("dets", stamp ms) (stamp None: an unstamped message) or ("end", 0);
# expected: the frames handed back after each event as (index, the box's x1 = the message's tag, or None)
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
    pytest.param(
        [("frame", 100), ("dets", 100.001)],
        [[], [(0, 100.001)]],
        id="a-stamp-1-microsecond-off-pairs",
    ),
    pytest.param(
        [("frame", 100), ("dets", 103)],
        [[], [(0, None)]],
        id="a-stamp-3-ms-off-is-another-camera-s",
    ),
    pytest.param(
        [("frame", 100), ("frame", 133), ("dets", None), ("dets", None)],
        [[], [], [(0, 1.0)], [(1, 2.0)]],
        id="unstamped-messages-pair-in-order",
    ),
    pytest.param(
        [("frame", 9000), ("dets", 9000), ("frame", 1000), ("frame", 1033), ("dets", 1000), ("dets", 1033)],
        [[], [(0, 9000.0)], [], [], [(1, 1000.0)], [(2, 1033.0)]],
        id="a-backward-clock-jump-loses-nothing",
    ),
]


@pytest.mark.parametrize(("events", "expected"), CASES)
def test_topic_pairing(
    events: list[tuple[str, float | None]], expected: list[list[tuple[int, float | None]]]
) -> None:
    src = TopicDetections("/det", frozenset({3}), max_pending=2)
    index = 0
    unstamped = 0
    got: list[list[tuple[int, float | None]]] = []
    for step, (kind, stamp) in enumerate(events):
        final = False
        log_time = 10_000 * MS + step  # every message logged after the ones before it
        if kind == "frame":
            assert stamp is not None
            src.push_frame(_frame(index, round(stamp * MS), log_time=log_time))
            index += 1
        elif kind == "dets":
            if stamp is None:
                unstamped += 1
                src.push_detections(0, _dets(float(unstamped)), log_time)
            else:
                src.push_detections(round(stamp * MS), _dets(float(stamp)), log_time)
        else:
            final = True
        out = src.ready(final)
        got.append(
            [
                (f.index, round(float(f.detections.boxes[0, 0]), 3) if len(f.detections.scores) else None)
                for f in out
            ]
        )
    assert got[: len(expected)] == expected
    handed = [i for step in got for i, _ in step]
    assert handed == sorted(handed)  # frame order never changes
    assert src.frames_without_detections == sum(1 for step in got for _, x in step if x is None)
    assert src.description == "topic /det" and src.topic_ids == frozenset({3}) and src.kind == "topic"


def test_the_nearest_message_wins_and_one_nearer_the_next_frame_waits_for_it() -> None:
    src = TopicDetections("/det", frozenset({1}), tolerance_ns=20 * MS)
    src.push_frame(_frame(0, 100 * MS))
    src.push_frame(_frame(1, 133 * MS))
    src.push_detections(118 * MS, _dets(118.0), 1)  # 18 ms after frame 0, 15 ms before frame 1
    src.push_detections(101 * MS, _dets(101.0), 2)
    out = src.ready(True)
    assert [float(f.detections.boxes[0, 0]) for f in out] == [101.0, 118.0]
    assert src.pairing()["frames_paired_by_stamp"] == 2


def test_most_frames_unpaired_is_a_loud_warning_with_the_offset() -> None:
    src = TopicDetections("/det", frozenset({1}))
    for k in range(10):
        src.push_frame(_frame(k, (100 + 33 * k) * MS))
        src.push_detections((100 + 33 * k + 12) * MS, _dets(1.0), k)  # the detector's own clock, +12 ms
        src.ready(False)
    src.ready(True)
    (warning,) = src.finish(10)
    assert "10 of 10 frames got no detections from /det" in warning and "+12.000 ms" in warning
    pairing = src.pairing()
    assert pairing["messages_unmatched"] == 10 and pairing["unmatched_offset_ms_median"] == 12.0
    assert pairing["method"] == "none" and pairing["tolerance_ms"] == 1.0


def test_topic_pairing_bounds_the_bytes_held() -> None:
    src = TopicDetections("/det", frozenset({1}), max_pending=100, max_pending_bytes=25)
    src.push_frame(_frame(0, 100 * MS, size=10))
    src.push_frame(_frame(1, 200 * MS, size=10))
    assert src.ready(False) == [] and src.pending_bytes == 20
    src.push_frame(_frame(2, 300 * MS, size=10))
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
