"""Rows (GNSS and a map, a CSV) that match nothing: every bunch unassigned, and a warning says why."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.typesys.store import Typestore

from agrisort_logs.demo.sensors import GNSS_TOPIC, DemoSensors
from agrisort_logs.pipeline.process import ProcessOptions, RowOptions, process_recording
from converters.recording import SideTopic, sequence_to_recording


def _bad_fix(store: Typestore, version: int, k: int, stamp: int) -> Any:
    """A fix the receiver could not make: NaN, NO_FIX, or infinite, in turn."""
    t = store.types
    lat, status = [(float("nan"), 0), (45.0, -1), (float("inf"), 0)][k % 3]
    return t["sensor_msgs/msg/NavSatFix"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        ),
        status=t["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
        latitude=lat,
        longitude=7.0,
        altitude=0.0,
        position_covariance=np.zeros(9),
        position_covariance_type=0,
    )


def _process(rec: Path, out: Path, rows: RowOptions) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    summary = process_recording(rec, out, ProcessOptions(rows=rows))
    bunches: list[dict[str, Any]] = pq.read_table(summary.outputs["bunches"]).to_pylist()
    return bunches, json.loads(Path(summary.outputs["summary"]).read_text())


@pytest.mark.slow
def test_every_gnss_fix_unusable_leaves_every_bunch_unassigned_and_says_so(
    demo_seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    rec = tmp_path / "nofix.mcap"
    sequence_to_recording(
        demo_seq, rec, side_topics=[SideTopic(GNSS_TOPIC, "sensor_msgs/msg/NavSatFix", _bad_fix)]
    )
    row_map = DemoSensors(demo_seq).write_row_map(tmp_path / "rows.geojson")
    with caplog.at_level(logging.WARNING):
        bunches, summary = _process(rec, tmp_path / "out", RowOptions(gnss_topic=GNSS_TOPIC, row_map=row_map))
    assert bunches and {b["row_id"] for b in bunches} == {None}  # not a row named after the file
    assert summary["rows"] == {} and summary["unassigned_bunches"] == len(bunches)
    assert summary["sensors"]["gnss_fixes"] > 0 and summary["sensors"]["gnss_fixes_usable"] == 0
    warned = [r.getMessage() for r in caplog.records if "is in no row" in r.getMessage()]
    assert (
        len(warned) == 1
        and f"none of the {summary['sensors']['gnss_fixes']} fixes on {GNSS_TOPIC}" in warned[0]
    )


@pytest.mark.slow
def test_a_row_map_with_longitude_and_latitude_swapped_is_warned_about(
    demo_seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    sensors = DemoSensors(demo_seq)
    rec = tmp_path / "walk.mcap"
    sequence_to_recording(demo_seq, rec, side_topics=sensors.side_topics())
    row_map = sensors.write_row_map(tmp_path / "rows.geojson")
    doc = json.loads(row_map.read_text())
    for f in doc["features"]:
        f["geometry"]["coordinates"] = [[lat, lon] for lon, lat in f["geometry"]["coordinates"]]
    row_map.write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING):
        bunches, _ = _process(
            rec, tmp_path / "out", RowOptions(gnss_topic=GNSS_TOPIC, row_map=row_map, depth_topic="")
        )
    assert bunches and {b["row_id"] for b in bunches} == {None}
    warned = [r.getMessage() for r in caplog.records if "is in no row" in r.getMessage()]
    assert len(warned) == 1 and "[longitude, latitude]" in warned[0], warned


@pytest.mark.slow
def test_a_rows_csv_of_another_day_is_warned_about(
    demo_seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    rec = tmp_path / "walk.mcap"
    sequence_to_recording(demo_seq, rec, max_frames=30)
    csv = tmp_path / "rows.csv"
    csv.write_text("recording,row_id,start,end\nwalk,7,0,1000\n")  # a range long before the recording
    with caplog.at_level(logging.WARNING):
        bunches, _ = _process(rec, tmp_path / "out", RowOptions(rows_csv=csv))
    assert bunches and {b["row_id"] for b in bunches} == {None}
    warned = [r.getMessage() for r in caplog.records if "is in no row" in r.getMessage()]
    assert len(warned) == 1 and f"no time range of {csv} for walk" in warned[0], warned
