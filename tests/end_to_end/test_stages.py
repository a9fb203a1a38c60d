"""Each stage used on its own from Python, as docs/python.md shows: the same tracks as ``process``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from agrisort_logs.detect import Detections, Frame, TopicDetections
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import MessageDecoder, decode_image, image_message, open_recording, pick_cameras
from agrisort_logs.rosmsgs import decode_detections, make_typestore
from converters.recording import sequence_to_recording
from tracker import AgriSORT, TrackerConfig


@pytest.mark.slow
def test_stages_by_hand_give_the_tracks_of_process(demo_seq: Path, tmp_path: Path) -> None:
    rec_path = sequence_to_recording(demo_seq, tmp_path / "row.mcap", detections_latency_ns=20_000_000).path
    rows: list[tuple[int, int]] = []  # (frame index, track id)
    with open_recording(rec_path) as rec:  # 1. the reader: raw messages in log-time order
        store = make_typestore(rec.ros_version)  # one type store for the run
        decoder = MessageDecoder(rec.ros_version, store)
        (camera,) = pick_cameras(rec, decoder, [])  # the only colour image topic
        det_ids = frozenset(t.id for t in rec.topics.values() if t.topic == "/camera/detections")
        source = TopicDetections("/camera/detections", det_ids)  # 2. detections, paired by stamp
        tracker = AgriSORT(TrackerConfig.preset("default"))  # 3. the algorithm, no I/O
        n = 0

        def track(frames: list[Frame]) -> None:
            for frame in frames:
                decoded = decode_image(frame.image, grey=True)
                d = frame.detections
                tracks = tracker.update(
                    d.boxes,
                    d.scores,
                    decoded.image,
                    timestamp=frame.stamp_ns * 1e-9,
                    image_size=(decoded.width, decoded.height),
                )
                rows.extend((frame.index, int(i)) for i in tracks.ids)

        for msg in rec.messages():
            info = rec.topics[msg.topic_id]
            if info.topic == camera.topic:
                img = image_message(info.msgtype, decoder.decode(info, msg.data), encoding=info.encoding)
                source.push_frame(Frame(n, msg.log_time, img.stamp_ns, img.frame_id, img))
                n += 1
            elif msg.topic_id in det_ids:
                d = decode_detections(decoder.decode(info, msg.data))
                source.push_detections(d.stamp_ns, Detections(d.boxes, d.scores, d.class_ids), msg.log_time)
            track(source.ready(final=False))
        track(source.ready(final=True))

    summary = process_recording(rec_path, tmp_path / "out", ProcessOptions(fast_decode=False))
    table = pq.read_table(summary.outputs["tracks"]).to_pydict()
    current = list(zip(table["frame_index"], table["track_id"], strict=True))
    cam = summary.cameras[0]
    assert tracker.track_count == cam.tracks_before_stitching > 0
    # 5. the counting stage: process stitches the tracklets of one bunch; its merges say which became which
    final = {m["merged"]: m["kept"] for m in cam.merges}
    assert cam.tracks == tracker.track_count - len(final)
    # process also writes each confirmed track's earlier (backfilled) boxes; the per-frame reports agree
    assert {(f, final.get(i, i)) for f, i in rows} <= set(current)
    assert len(set(np.array(rows)[:, 1])) == tracker.track_count
    assert len(set(table["track_id"])) == cam.tracks
