"""process's counting stage on real recordings: rows from a topic, a CSV, metadata or GNSS; depth sizes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.typesys.store import Typestore

from agrisort_logs.cli import main
from agrisort_logs.count import RowRangesError
from agrisort_logs.demo.sensors import DEPTH_TOPIC, GNSS_TOPIC, DemoSensors
from agrisort_logs.errors import TopicError, UsageError
from agrisort_logs.pipeline.process import ProcessOptions, RowOptions, process_recording
from converters.recording import DEFAULT_START_NS, SideTopic, sequence_to_recording


def _row_topic(switch_at: int) -> SideTopic:
    """A row topic that says row A until frame ``switch_at``, then row B (published every 5 frames)."""

    def message(store: Typestore, version: int, k: int, stamp: int) -> Any:
        if k % 5:
            return None
        return store.types["std_msgs/msg/String"](data="A" if k < switch_at else "B")

    return SideTopic("/row", "std_msgs/msg/String", message)


@pytest.fixture(scope="module")
def recording(demo_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo sequence as a recording with a row topic that changes half-way, plus the demo's sensors."""
    sensors = DemoSensors(demo_seq)
    out = tmp_path_factory.mktemp("rows") / "walk.mcap"
    sequence_to_recording(
        demo_seq, out, compression="zstd", side_topics=[_row_topic(30), *sensors.side_topics()]
    )
    return out


def _bunches(summary: Any) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = pq.read_table(summary.outputs["bunches"]).to_pylist()
    return rows


def _best_frame(b: dict[str, Any], fps: float) -> float:
    """The frame a bunch was best seen in (the demo's frames are stamped from DEFAULT_START_NS)."""
    return (b["best_stamp_ns"] - DEFAULT_START_NS) * fps / 1e9


@pytest.mark.slow
def test_rows_from_a_topic(recording: Path, tmp_path: Path) -> None:
    opts = ProcessOptions(rows=RowOptions(row_topic="/row", depth_topic=""))
    summary = process_recording(recording, tmp_path, opts)
    bunches = _bunches(summary)
    assert {b["row_id"] for b in bunches} == {"A", "B"}
    for b in bunches:  # each bunch in the row the topic named where it was best seen
        assert b["row_id"] == ("A" if _best_frame(b, 15.0) < 30 else "B")
    assert summary.rows == {r: sum(b["row_id"] == r for b in bunches) for r in ("A", "B")}
    assert all(b["distance_m"] is None and b["width_cm"] is None for b in bunches)  # no depth asked


@pytest.mark.slow
def test_rows_from_a_csv(recording: Path, tmp_path: Path) -> None:
    start = DEFAULT_START_NS
    switch = start + round(20 * 1e9 / 15.0)
    csv = tmp_path / "rows.csv"
    csv.write_text(f"recording,row_id,start,end\nwalk,7,{start},{switch}\nwalk,8,{switch},\nother,9,0,1\n")
    summary = process_recording(recording, tmp_path / "out", ProcessOptions(rows=RowOptions(rows_csv=csv)))
    bunches = _bunches(summary)
    assert {b["row_id"] for b in bunches} == {"7", "8"}
    for b in bunches:
        assert b["row_id"] == ("7" if b["best_stamp_ns"] < switch else "8")


@pytest.mark.slow
def test_rows_from_gnss_and_a_row_map_with_sizes(recording: Path, demo_seq: Path, tmp_path: Path) -> None:
    sensors = DemoSensors(demo_seq)
    row_map = sensors.write_row_map(tmp_path / "rows.geojson")
    opts = ProcessOptions(rows=RowOptions(row_topic="/row", gnss_topic=GNSS_TOPIC, row_map=row_map))
    summary = process_recording(recording, tmp_path / "out", opts)
    bunches = _bunches(summary)
    assert {b["row_id"] for b in bunches} == {"row-1"}  # the map wins over the topic
    truth = sensors.bunch_sizes(demo_seq)
    seen = np.unique(np.loadtxt(demo_seq / "gt" / "gt.txt", delimiter=",")[:, 1]).astype(int)
    widths = [b["width_cm"] for b in bunches if b["width_cm"] is not None]
    assert len(widths) >= 0.8 * len(bunches)
    assert np.median(widths) == pytest.approx(np.median(truth[seen - 1, 0]), rel=0.10)
    y = pq.read_table(summary.outputs["yield"]).to_pylist()
    assert [r["row_id"] for r in y] == ["row-1"] and y[0]["bunches_per_m"] > 0
    meta = pq.read_metadata(summary.outputs["yield"]).metadata
    settings = json.loads(meta[b"agrisort_logs.settings"])
    assert settings["rows"]["gnss_topic"] == GNSS_TOPIC
    s = json.loads(Path(summary.outputs["summary"]).read_text())
    assert s["sensors"]["depth_topic"] == DEPTH_TOPIC and s["sensors"]["boxes_with_depth"] > 0


@pytest.mark.slow
def test_depth_found_without_being_named(recording: Path, tmp_path: Path) -> None:
    """RealSense's aligned_depth_to_color topic and the camera_info beside the colour topic are found."""
    summary = process_recording(recording, tmp_path, ProcessOptions())
    tracks = pq.read_table(summary.outputs["tracks"])
    assert tracks.column("depth_m").null_count < tracks.num_rows
    assert summary.sensors["camera_info_topic"] == "/camera/color/camera_info"
    assert {b["row_id"] for b in _bunches(summary)} == {"walk"}  # one recording, one row, by its name


@pytest.mark.parametrize(
    ("rows", "error", "match"),
    [
        pytest.param(RowOptions(row_topic="/nope"), TopicError, "no topic /nope", id="missing-row-topic"),
        pytest.param(RowOptions(row_topic=GNSS_TOPIC), TopicError, "NavSatFix", id="wrong-type"),
        pytest.param(
            RowOptions(row_map=Path("x.geojson")), UsageError, "--gnss-topic", id="map-without-gnss"
        ),
        pytest.param(
            RowOptions(depth_topic="/camera/detections"), TopicError, "Detection2DArray", id="not-depth"
        ),
    ],
)
def test_bad_row_options_fail_before_anything_is_written(
    recording: Path, tmp_path: Path, rows: RowOptions, error: type[Exception], match: str
) -> None:
    with pytest.raises(error, match=match):
        process_recording(recording, tmp_path, ProcessOptions(rows=rows))
    assert not (tmp_path / "walk").exists()


@pytest.mark.slow
def test_a_csv_without_this_recording(recording: Path, tmp_path: Path) -> None:
    csv = tmp_path / "rows.csv"
    csv.write_text("recording,row_id,start,end\nother,1,0,1\n")
    with pytest.raises(RowRangesError, match="other"):
        process_recording(recording, tmp_path / "out", ProcessOptions(rows=RowOptions(rows_csv=csv)))
    assert not (tmp_path / "out" / "walk").exists()


@pytest.mark.slow
def test_cli_row_flags(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["process", str(recording), "--out", str(out), "--row-topic", "/row", "--no-progress"]) == 0
    assert "| walk.mcap |" in capsys.readouterr().out
    assert main(["yield", str(out / "walk"), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert {r["row_id"] for r in table["rows"]} == {"A", "B"}
    assert main(["process", str(recording), "--out", str(out), "--row-map", "rows.geojson"]) == 2
    assert "--row-map" in capsys.readouterr().err


@pytest.mark.slow
def test_two_passes_of_one_row_count_each_bunch_once(
    recording: Path, demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The row walked twice (a second recording, its GNSS with other noise): with world positions the
    yield over both counts each bunch once; without them it adds the passes and says so."""
    sensors = DemoSensors(demo_seq, seed=12)
    second = tmp_path / "walk2.mcap"
    sequence_to_recording(demo_seq, second, compression="zstd", side_topics=sensors.side_topics())
    row_map = sensors.write_row_map(tmp_path / "rows.geojson")
    counts = {}
    for side in ("left", None):
        out = tmp_path / f"out-{side}"
        flags = ["--gnss-topic", GNSS_TOPIC, "--row-map", str(row_map), "--no-progress"]
        flags += ["--camera-side", side] if side else []
        assert main(["process", str(recording), str(second), "--out", str(out), *flags]) == 0
        capsys.readouterr()
        assert main(["yield", str(out), "--json"]) == 0
        (row,) = json.loads(capsys.readouterr().out)["rows"]
        one = pq.read_table(out / "walk" / "bunches.parquet").num_rows
        counts[side] = (row["bunches"], row["sides_merged"], one)
        assert row["row_length_m"] > 0 and row["bunches_per_m"] > 0  # the lengths the processed folders knew
    placed, unplaced = counts["left"], counts[None]
    assert placed[1] is True and abs(placed[0] - placed[2]) <= 1  # the second pass adds (almost) nothing
    assert unplaced == (2 * unplaced[2], False, unplaced[2])  # added, and flagged
