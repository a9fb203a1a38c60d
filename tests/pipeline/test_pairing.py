"""Detections paired with images whatever their stamps, and bad detections dropped, not fatal: recordings
written with mcap's Writer in tmp_path, processed end to end."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from recordings import (
    COMPRESSED,
    DET_TOPIC,
    DETECTIONS_TYPE,
    FRAMES,
    McapTopic,
    compressed_image_cdr,
    detections_cdr,
    frame_jpegs,
    render,
    sequence_detections,
    stamp_of,
    write_mcap,
)

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.rosmsgs import make_typestore

IMAGE = "/camera/color/image_raw/compressed"
LATENCY_NS = 20_000_000


def _recording(
    tmp_path: Path,
    image_stamp: list[int],
    det_stamp: list[int],
    boxes: list[np.ndarray] | None = None,
    scores: list[np.ndarray] | None = None,
) -> Path:
    """An MCAP of the rendered row: image k logged at stamp_of(k) with header ``image_stamp[k]``, its
    detections logged LATENCY_NS later with header ``det_stamp[k]``."""
    seq = render(tmp_path / "seq")
    store = make_typestore(2)
    jpegs = frame_jpegs(seq)
    dets = sequence_detections(seq, len(jpegs))
    msgs = []
    for k, data in enumerate(jpegs):
        log = stamp_of(k)
        b = dets[k][0] if boxes is None else boxes[k]
        s = dets[k][1] if scores is None else scores[k]
        msgs.append((0, log, compressed_image_cdr(store, image_stamp[k], data)))
        msgs.append((1, log + LATENCY_NS, detections_cdr(store, det_stamp[k], b, s)))
    msgs.sort(key=lambda m: m[1])
    return write_mcap(
        tmp_path / "rec.mcap", [McapTopic(IMAGE, COMPRESSED), McapTopic(DET_TOPIC, DETECTIONS_TYPE)], msgs
    )


def _run(path: Path, out: Path) -> tuple[dict[str, object], int, int]:
    summary = process_recording(path, out)
    cam = summary.cameras[0]
    assert cam.frames_decoded == FRAMES
    return cam.pairing, cam.frames_without_detections, cam.detections


CASES = [
    pytest.param(lambda s: s, "stamp", id="exact-stamps"),
    pytest.param(lambda s: s + 1_000, "stamp", id="detections-stamped-1-microsecond-late"),
    pytest.param(lambda s: s - 1_000, "stamp", id="detections-stamped-1-microsecond-early"),
]


@pytest.mark.parametrize(("shift", "method"), CASES)
@pytest.mark.slow
def test_stamped_detections_pair_within_the_tolerance(tmp_path: Path, shift: object, method: str) -> None:
    stamps = [stamp_of(k) for k in range(FRAMES)]
    path = _recording(tmp_path, stamps, [shift(s) for s in stamps])  # type: ignore[operator]
    pairing, missing, n = _run(path, tmp_path / "out")
    assert missing == 0 and n > 0
    assert pairing["method"] == method and pairing["frames_paired_by_stamp"] == FRAMES


@pytest.mark.slow
def test_unstamped_detections_pair_in_order(tmp_path: Path) -> None:
    path = _recording(tmp_path, [0] * FRAMES, [0] * FRAMES)  # neither images nor detections stamped
    pairing, missing, n = _run(path, tmp_path / "out")
    assert missing == 0 and n > 0
    assert pairing["method"] == "order" and pairing["frames_paired_by_order"] == FRAMES
    exact = _recording(
        tmp_path / "exact", [stamp_of(k) for k in range(FRAMES)], [stamp_of(k) for k in range(FRAMES)]
    )
    a = pq.read_table(tmp_path / "out" / "rec" / "detections.parquet").to_pydict()
    b = pq.read_table(process_recording(exact, tmp_path / "o2").outputs["detections"]).to_pydict()
    assert (a["frame_index"], a["x"]) == (b["frame_index"], b["x"])  # the same frames got the same boxes


@pytest.mark.slow
def test_detector_clock_is_a_loud_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    stamps = [stamp_of(k) for k in range(FRAMES)]
    path = _recording(tmp_path, stamps, [s + 12_000_000 for s in stamps])  # the detector's own clock
    with caplog.at_level(logging.WARNING):
        pairing, missing, _ = _run(path, tmp_path / "out")
    assert missing == FRAMES and pairing["messages_unmatched"] == FRAMES
    assert pairing["unmatched_offset_ms_median"] == 12.0
    (warning,) = [r.getMessage() for r in caplog.records if "got no detections" in r.getMessage()]
    assert "rec.mcap" in warning and f"{FRAMES} of {FRAMES} frames" in warning and "+12.000 ms" in warning
    with caplog.at_level(logging.WARNING):
        summary = process_recording(path, tmp_path / "wide", ProcessOptions(pair_tolerance_s=0.015))
    assert summary.cameras[0].frames_without_detections == 0  # a wider tolerance pairs them


def test_a_backward_clock_jump_loses_no_detections(tmp_path: Path) -> None:
    jump = 8_000_000_000
    stamps = [stamp_of(k) - (jump if k >= FRAMES // 2 else 0) for k in range(FRAMES)]
    pairing, missing, _ = _run(_recording(tmp_path, stamps, stamps), tmp_path / "out")
    assert missing == 0 and pairing["frames_paired_by_stamp"] == FRAMES


BAD = [
    pytest.param([np.nan, 10, 50, 60], 0.9, "not finite", id="nan-box"),
    pytest.param([10, 10, np.inf, 60], 0.9, "not finite", id="inf-box"),
    pytest.param([10, 10, 50, 60], np.nan, "not finite", id="nan-score"),
    pytest.param([50, 10, 50, 60], 0.9, "empty or negative size", id="zero-width"),
    pytest.param([50, 60, 10, 10], 0.9, "empty or negative size", id="negative-size"),
    pytest.param([-5000, -5000, 5000, 5000], 0.9, "absurd size", id="absurd-size"),
    pytest.param([900, 900, 950, 950], 0.9, "outside the image", id="outside-the-image"),
]


@pytest.mark.parametrize(("box", "score", "reason"), BAD)
@pytest.mark.slow
def test_a_bad_detection_is_dropped_and_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, box: list[float], score: float, reason: str
) -> None:
    seq = render(tmp_path / "seq")
    dets = sequence_detections(seq, FRAMES)
    boxes = [d[0] for d in dets]
    scores = [d[1] for d in dets]
    boxes[5] = np.vstack([boxes[5], np.array(box, dtype=np.float64)])
    scores[5] = np.append(scores[5], score)
    stamps = [stamp_of(k) for k in range(FRAMES)]
    path = _recording(tmp_path, stamps, stamps, boxes, scores)
    with caplog.at_level(logging.WARNING):
        summary = process_recording(path, tmp_path / "out")
    cam = summary.cameras[0]
    assert cam.frames_decoded == FRAMES and cam.detections_dropped == {reason: 1}
    assert cam.detections == sum(len(s) for s in scores) - 1 and cam.tracks > 0
    (warning,) = [r.getMessage() for r in caplog.records if "detections dropped" in r.getMessage()]
    assert "rec.mcap" in warning and reason in warning and "frame 5" in warning
    table = pq.read_table(summary.outputs["detections"]).to_pydict()
    assert np.isfinite(table["x"]).all() and len(table["x"]) == cam.detections


@pytest.mark.slow
def test_det_txt_frames_beyond_the_recording_are_warned_about(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    seq = render(tmp_path / "seq")
    stamps = [stamp_of(k) for k in range(FRAMES)]
    path = _recording(tmp_path, stamps, stamps)
    det = tmp_path / "det.txt"
    lines = (seq / "det" / "det.txt").read_text().splitlines()
    det.write_text("\n".join([*lines, f"{FRAMES + 3},-1,10,10,20,20,0.9,-1,-1,-1"]) + "\n")
    with caplog.at_level(logging.WARNING):
        summary = process_recording(
            path, tmp_path / "out", ProcessOptions(detections_files={"": det}, image_topics=[IMAGE])
        )
    cam = summary.cameras[0]
    assert cam.frames_decoded == FRAMES and cam.pairing["method"] == "file frame number"
    (warning,) = [r.getMessage() for r in caplog.records if "beyond the recording" in r.getMessage()]
    assert str(det) in warning and f"frames {FRAMES + 3} to {FRAMES + 3}" in warning
