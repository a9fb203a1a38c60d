"""A bunch that enters the view in the very last frame (end_confirm, AgriSORT.finish): ``track`` reports it,
and ``process`` puts it in every output, in the frame it belongs to, as a box backfilled during the run."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from recordings import FRAMES, SPEC, render, stamp_of

from agrisort_logs.mot import read_results, read_sequence_info
from agrisort_logs.pipeline.process import ProcessOptions, ProcessSummary, process_recording
from agrisort_logs.pipeline.sequence import track_sequence
from agrisort_logs.write.outputs import CameraTopics
from converters.recording import sequence_to_recording
from tracker import TrackerConfig

LATE = (292.0, 130.0, 26.0, 50.0)  # x, y, w, h at the right edge, clear of the row's other bunches
LATE_SCORE = 0.75  # above end_score (0.7), below instant_score (0.8): one detection does not confirm it
CONFIGS = {
    "default": (TrackerConfig.preset("default"), True),
    "default, no stitching": (TrackerConfig.preset("default", offline_stitch=False), True),
    "end_confirm off": (TrackerConfig.preset("default", end_confirm=False), False),
    "paper": (TrackerConfig.preset("paper"), False),  # no held tracks in process
}


@pytest.fixture(scope="module")
def late_seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small rendered row, with one more detection in its last frame: a bunch coming into view."""
    seq = render(tmp_path_factory.mktemp("late"), SPEC)
    x, y, w, h = LATE
    with (seq / "det" / "det.txt").open("a", encoding="utf-8") as fh:
        fh.write(f"{FRAMES},-1,{x:.2f},{y:.2f},{w:.2f},{h:.2f},{LATE_SCORE:.4f},-1,-1,-1\n")
    return seq


@pytest.fixture(scope="module")
def late_mcap(late_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("late-mcap")
    return sequence_to_recording(late_seq, root / "late.mcap", detections_latency_ns=20_000_000).path


def _is_late(x: float, y: float, w: float, h: float) -> bool:
    return bool(np.allclose((x, y, w, h), LATE, atol=1e-3))


@pytest.mark.parametrize("name", list(CONFIGS))
def test_track_reports_the_bunch_entering_in_the_last_frame(
    late_seq: Path, tmp_path: Path, name: str
) -> None:
    config, reported = CONFIGS[name]
    info = read_sequence_info(late_seq)
    run = track_sequence(info, tmp_path, config)
    rows = read_results(tmp_path / f"{info.name}.txt")  # the results file, read back
    late = [r for r in rows if _is_late(*r[2:6])]
    without = track_sequence(info, None, replace(config, end_confirm=False))
    if not reported:
        assert late == []
        return
    ((frame, tid, *_, score),) = (tuple(r[:7]) for r in late)
    assert frame == FRAMES and score == pytest.approx(LATE_SCORE)
    assert rows[rows[:, 1] == tid].shape[0] == 1  # a track of its own, seen once
    assert run.tracks == without.tracks + 1 == len(set(rows[:, 1].astype(int)))
    assert len(rows) == len(without.rows) + 1


def _process(rec: Path, out: Path, config: TrackerConfig) -> tuple[ProcessSummary, Path]:
    summary = process_recording(rec, out, ProcessOptions(config=config))
    return summary, Path(summary.outputs["summary"]).parent


def _last_frame_topics(path: Path, image_topic: str) -> tuple[list[tuple[int, tuple[float, ...]]], int, int]:
    """annotated.mcap's last frame: its tracks message's (id, x, y, w, h), its track count, boxes drawn."""
    cam = CameraTopics(image_topic)
    last = stamp_of(FRAMES - 1)
    by_time: dict[str, dict[int, Any]] = {cam.tracks: {}, cam.track_count: {}, cam.annotations: {}}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(by_time)):
            by_time[channel.topic][message.log_time] = decoded
    (t,) = [
        t
        for t, m in by_time[cam.tracks].items()
        if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == last
    ]
    boxes = []
    for d in by_time[cam.tracks][t].detections:
        b = d.bbox
        cx, cy = b.center.position.x, b.center.position.y
        boxes.append((int(d.id), (cx - b.size_x / 2, cy - b.size_y / 2, b.size_x, b.size_y)))
    return boxes, int(by_time[cam.track_count][t].data), len(by_time[cam.annotations][t].points)


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.slow
def test_process_puts_the_bunch_entering_in_the_last_frame_in_every_output(
    late_mcap: Path, tmp_path: Path, name: str
) -> None:
    config, reported = CONFIGS[name]
    summary, folder = _process(late_mcap, tmp_path / "out", config)
    _, base = _process(late_mcap, tmp_path / "base", replace(config, end_confirm=False))  # all else alike
    cam = summary.cameras[0]
    tracks = pq.read_table(folder / "tracks.parquet").to_pylist()
    late = [r for r in tracks if _is_late(r["x"], r["y"], r["w"], r["h"])]
    boxes, count, drawn = _last_frame_topics(folder / "annotated.mcap", cam.image_topic)
    _, base_count, _ = _last_frame_topics(base / "annotated.mcap", cam.image_topic)
    bunches = pq.read_table(folder / "bunches.parquet").to_pylist()
    base_bunches = pq.read_table(base / "bunches.parquet").to_pylist()
    yield_ = sum(r["bunches"] for r in pq.read_table(folder / "yield.parquet").to_pylist())
    base_yield = sum(r["bunches"] for r in pq.read_table(base / "yield.parquet").to_pylist())
    assert count == drawn == len(boxes) == sum(r["stamp_ns"] == stamp_of(FRAMES - 1) for r in tracks)
    if not reported:
        assert late == [] and not any(_is_late(*b) for _, b in boxes)
        assert (count, len(bunches), yield_) == (base_count, len(base_bunches), base_yield)
        return
    # tracks.parquet: one row, in the last frame, a track of its own
    (row,) = late
    tid = row["track_id"]
    last = (FRAMES - 1, stamp_of(FRAMES - 1), "matched")
    assert (row["frame_index"], row["stamp_ns"], row["state"]) == last
    assert row["score"] == pytest.approx(LATE_SCORE) and [r["track_id"] for r in tracks].count(tid) == 1
    assert cam.tracks == cam.tracks_before_stitching - len(cam.merges) == len({r["track_id"] for r in tracks})
    # the annotated recording: its box in that frame's tracks topic, drawn, counted
    assert [b for i, b in boxes if i == tid] and _is_late(*next(b for i, b in boxes if i == tid))
    assert count == base_count + 1
    # bunches.parquet and the yield
    (bunch,) = [b for b in bunches if b["track_id"] == tid]
    assert (bunch["frames_seen"], bunch["best_stamp_ns"]) == (1, stamp_of(FRAMES - 1))
    assert len(bunches) == len(base_bunches) + 1 == summary.bunches
    assert yield_ == base_yield + 1 == sum(summary.rows.values()) + summary.unassigned_bunches
    shutil.rmtree(base)
