"""process counts each bunch once: the tracklets of a bunch seen again are stitched, and the final ids are
the same in tracks.parquet and in annotated.mcap's channels (a recording written and read back)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from converters.recording import sequence_to_recording
from tracker import TrackerConfig


def _channel_ids(path: Path) -> tuple[set[int], list[int]]:
    ids: set[int] = set()
    times: list[int] = []
    with path.open("rb") as fh:
        for _, channel, message, decoded in make_reader(
            fh, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            if channel.topic.endswith("/agrisort/tracks"):
                ids |= {int(d.id) for d in decoded.detections}
                times.append(message.log_time)
    return ids, times


@pytest.mark.slow
def test_the_final_ids_are_everywhere(demo_seq: Path, tmp_path: Path) -> None:
    rec = sequence_to_recording(demo_seq, tmp_path / "row.mcap", detections_latency_ns=20_000_000).path
    # world memory off: the U-turn leaves tracklets for stitching to join (the default re-finds them online)
    options = ProcessOptions(config=TrackerConfig.preset("default", world_memory=False))
    summary = process_recording(rec, tmp_path / "out", options)
    cam = summary.cameras[0]
    assert cam.tracks == cam.tracks_before_stitching - len(cam.merges) and cam.merges  # the U-turn: merges
    assert all(m["gap_frames"] > 0 and 0 <= m["distance"] < 1 for m in cam.merges)
    table = pq.read_table(summary.outputs["tracks"]).to_pydict()
    ids = set(table["track_id"])
    assert len(ids) == cam.tracks and not ids & {m["merged"] for m in cam.merges}
    keys = Counter(zip(table["frame_index"], table["track_id"], strict=True))
    assert max(keys.values()) == 1  # one box per bunch and frame
    channel_ids, times = _channel_ids(Path(summary.outputs["annotated"]))
    assert channel_ids <= ids and len(channel_ids) == len(ids)
    assert times == sorted(times) and len(times) == cam.frames_decoded  # read back in log-time order
    assert "stitch" in summary.timings_s
    assert not list((tmp_path / "out" / "row").glob(".*"))  # no spool left in the output folder


@pytest.mark.slow
def test_the_paper_preset_stays_causal(demo_seq: Path, tmp_path: Path) -> None:
    rec = sequence_to_recording(demo_seq, tmp_path / "row.mcap").path
    summary = process_recording(rec, tmp_path / "out", ProcessOptions(config=TrackerConfig.preset("paper")))
    cam = summary.cameras[0]
    assert cam.merges == [] and cam.tracks == cam.tracks_before_stitching
    assert "stitch" not in summary.timings_s


@pytest.mark.slow
def test_row_positions_are_the_true_world_positions(demo_seq: Path, tmp_path: Path) -> None:
    """row_x, row_y: each box centre carried into the first frame's pixels by the chained motion, which
    the true chained motion of the demo row (camera/homographies.txt) confirms."""
    rec = sequence_to_recording(demo_seq, tmp_path / "row.mcap").path
    summary = process_recording(rec, tmp_path / "out")
    t = pq.read_table(summary.outputs["tracks"]).to_pydict()
    truth = np.loadtxt(demo_seq / "camera" / "homographies.txt", delimiter=",")[:, 1:].reshape(-1, 3, 3)
    chain = [np.eye(3)]
    for m in truth[1:]:
        chain.append(m @ chain[-1])
    to_first = [np.linalg.inv(c) for c in chain]
    err = []
    for f, x, y, w, h, rx, ry, state in zip(
        t["frame_index"], t["x"], t["y"], t["w"], t["h"], t["row_x"], t["row_y"], t["state"], strict=True
    ):
        if state != "matched":
            continue
        p = to_first[f] @ np.array([x + w / 2, y + h / 2, 1.0])
        err.append(np.hypot(p[0] / p[2] - rx, p[1] / p[2] - ry))
    assert np.median(err) < 5.0  # the estimated row frame follows the true one (drift included)
    per_id: dict[int, list[tuple[float, float]]] = {}
    for i, rx, ry, state in zip(t["track_id"], t["row_x"], t["row_y"], t["state"], strict=True):
        if state == "matched":
            per_id.setdefault(i, []).append((rx, ry))
    spread = [np.median(np.linalg.norm(np.array(v) - np.median(v, axis=0), axis=1)) for v in per_id.values()]
    assert np.median(spread) < 10.0  # a static bunch stays in one place of the row frame
