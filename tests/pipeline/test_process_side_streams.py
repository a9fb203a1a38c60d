"""Side streams a driver got wrong: an uncalibrated camera, a focal length of 1e-300, undecodable fixes.

Each is counted in summary.json with one warning per stream, and everything else of the recording is kept.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.typesys.store import Typestore

from agrisort_logs.demo.sensors import GNSS_TOPIC, INFO_TOPIC, DemoSensors
from agrisort_logs.pipeline.process import ProcessOptions, RowOptions, process_recording
from converters.recording import SideTopic, sequence_to_recording


def _with_k(sensors: DemoSensors, k: list[float]) -> list[SideTopic]:
    """The demo's side topics, its camera info's K replaced."""

    def info(store: Typestore, version: int, i: int, stamp: int) -> Any:
        msg = sensors._info(store, version, i, stamp)
        return None if msg is None else dataclasses.replace(msg, k=np.asarray(k, np.float64))  # type: ignore[type-var]

    return [
        SideTopic(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", info) if t.topic == INFO_TOPIC else t
        for t in sensors.side_topics()
    ]


@pytest.mark.parametrize(
    "k",
    [[0.0] * 9, [math.nan] * 9, [1e-300, 0, 320, 0, 1e-300, 180, 0, 0, 1]],
    ids=["zeros", "nan", "tiny-focal"],
)
@pytest.mark.slow
def test_an_unusable_camera_info_leaves_sizes_empty_and_keeps_the_rest(
    demo_seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture, k: list[float]
) -> None:
    sensors = DemoSensors(demo_seq)
    rec = tmp_path / "walk.mcap"
    sequence_to_recording(demo_seq, rec, side_topics=_with_k(sensors, k))
    with caplog.at_level(logging.WARNING):
        summary = process_recording(rec, tmp_path / "out", ProcessOptions())
    bunches = pq.read_table(summary.outputs["bunches"]).to_pylist()
    assert bunches and all(b["width_cm"] is None and b["height_cm"] is None for b in bunches)
    s = json.loads(Path(summary.outputs["summary"]).read_text())
    assert s["sensors"]["skipped"]["info"] == 4  # every one of the 60 frames' 4 camera infos
    warned = [r.getMessage() for r in caplog.records if INFO_TOPIC in r.getMessage()]
    assert len(warned) == 1 and "the camera is not calibrated" in warned[0], warned
    assert "give the intrinsics" not in warned[0]


@pytest.mark.slow
def test_undecodable_fixes_are_counted_with_one_warning(
    demo_seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    def garbled(store: Typestore, version: int, i: int, stamp: int) -> bytes:
        return b"\x00\x01\x00\x00garbled"

    rec = tmp_path / "walk.mcap"
    sequence_to_recording(
        demo_seq, rec, side_topics=[SideTopic(GNSS_TOPIC, "sensor_msgs/msg/NavSatFix", garbled)]
    )
    with caplog.at_level(logging.WARNING):
        summary = process_recording(
            rec, tmp_path / "out", ProcessOptions(rows=RowOptions(gnss_topic=GNSS_TOPIC))
        )
    s = json.loads(Path(summary.outputs["summary"]).read_text())
    assert s["sensors"]["skipped"] == {"gnss": 60} and s["sensors"]["gnss_fixes"] == 0
    warned = [r.getMessage() for r in caplog.records if GNSS_TOPIC in r.getMessage()]
    assert len(warned) == 1 and "skipped" in warned[0], warned
    assert s["bunches"] > 0


@pytest.mark.slow
def test_a_det_txt_row_that_is_not_a_number_is_counted_in_the_summary(demo_seq: Path, tmp_path: Path) -> None:
    rec = tmp_path / "walk.mcap"
    sequence_to_recording(demo_seq, rec, detections_topic=None)
    det = tmp_path / "det.txt"
    lines = (demo_seq / "det" / "det.txt").read_text().splitlines()
    det.write_text("\n".join(["1,-1,nan,10,20,20,0.9", "2,-1,10,10,0,20,0.9", *lines]) + "\n")
    summary = process_recording(rec, tmp_path / "out", ProcessOptions(detections_files={"": det}))
    s = json.loads(Path(summary.outputs["summary"]).read_text())
    (camera,) = s["cameras"]
    assert camera["detections_dropped"] == {"not finite": 1, "empty or negative size": 1}
