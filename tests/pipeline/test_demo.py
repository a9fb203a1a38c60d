from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.mot import read_detections, read_sequence_info
from tracker import AgriSORT, TrackerConfig


def test_render_is_deterministic(tmp_path: Path) -> None:
    spec = DemoSpec(frames=8, width=320, height=180, bunches=5)
    a = render_demo(tmp_path / "a", spec)
    b = render_demo(tmp_path / "b", spec)
    for rel in ("gt/gt.txt", "det/det.txt", "camera/homographies.txt", "img1/000008.jpg"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes()
    info = read_sequence_info(a)
    assert (info.length, info.width, info.height) == (8, 320, 180)


def test_u_turn_keeps_ids_with_world_memory(demo_seq: Path) -> None:
    """The demo camera walks out and back: with the true motion, a bunch seen twice keeps one ID."""
    info = read_sequence_info(demo_seq)
    dets = read_detections(demo_seq / "det" / "det.txt")
    truth = np.loadtxt(demo_seq / "camera" / "homographies.txt", delimiter=",")[:, 1:].reshape(-1, 3, 3)
    gt = np.loadtxt(demo_seq / "gt" / "gt.txt", delimiter=",")
    counts = {}
    for preset in ("default", "paper"):
        tracker = AgriSORT(TrackerConfig.preset(preset, fps=info.frame_rate, cmc="none"))
        for k in range(1, info.length + 1):
            d = dets.get(k)
            boxes = d.boxes if d else np.zeros((0, 4))
            scores = d.scores if d else np.zeros(0)
            tracker.update(boxes, scores, motion=truth[k - 1], image_size=(info.width, info.height))
        counts[preset] = tracker.track_count
    n_gt = len(np.unique(gt[:, 1]))
    assert abs(counts["default"] - n_gt) <= 1
    assert counts["paper"] > counts["default"]  # without memory, bunches seen again get new IDs


@pytest.mark.slow
def test_demo_command_processes_its_own_field_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The README's main command: a self-written ROS 2 MCAP field recording, processed end to end, scored."""

    from mcap.reader import make_reader

    from agrisort_logs.cli import main

    assert main(["demo", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    recording = tmp_path / "recordings" / "demo_row.mcap"
    with recording.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert types == {
        "/camera/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/camera/detections": "vision_msgs/msg/Detection2DArray",
        "/camera/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
        "/camera/color/camera_info": "sensor_msgs/msg/CameraInfo",
        "/gnss/fix": "sensor_msgs/msg/NavSatFix",
        "/row_id": "std_msgs/msg/String",
    }
    processed = tmp_path / "processed" / "demo_row"
    assert {p.name for p in processed.iterdir()} == {
        "annotated.mcap",
        "tracks.parquet",
        "detections.parquet",
        "bunches.parquet",
        "yield.parquet",
        "motion.parquet",
        "foxglove-layout.json",
        "summary.json",
    }
    run = json.loads((processed / "summary.json").read_text())
    cam = run["cameras"][0]
    assert cam["frames_decoded"] == 150 and cam["frames_without_detections"] == 0 and not run["truncated"]
    combined = next(line for line in out.splitlines() if line.startswith("| COMBINED"))
    cells = [c.strip() for c in combined.strip("|").split("|")]
    mota, idf1, hota = (float(c.rstrip("%")) for c in cells[1:4])
    assert idf1 > 90 and mota > 85 and hota > 80, combined
    _check_yield(tmp_path, processed, out)
    tables = [block for block in out.strip().split("\n\n") if block.startswith("|")]
    assert tables[-1].startswith("| row | bunches | true bunches |"), out  # the README: it ends with this
    assert tables[-2].startswith("| sequence | MOTA |")


def _check_yield(tmp_path: Path, processed: Path, out: str) -> None:
    """The demo's rows, positions and sizes: within 3% of the true count, sizes within 10% of the truth."""
    import pyarrow.parquet as pq

    seq = tmp_path / "sequences" / "DemoRow"
    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
    seen = np.unique(gt[:, 1]).astype(int)
    truth = np.loadtxt(seq / "truth" / "bunches.csv", delimiter=",", skiprows=1, ndmin=2)[seen - 1]
    rows = {r["row_id"]: r for r in pq.read_table(processed / "yield.parquet").to_pylist()}
    assert set(rows) == {"row-1"}  # placed by GNSS on the map's filmed row, none on the next or unassigned
    row = rows["row-1"]
    assert abs(row["bunches"] - len(seen)) <= max(1, 0.03 * len(seen))
    assert row["row_length_m"] == pytest.approx(
        float(json.loads((seq / "truth" / "meta.json").read_text())["row_length_m"]), rel=1e-3
    )
    assert row["median_width_cm"] == pytest.approx(np.median(truth[:, 1]), rel=0.10)
    assert row["median_height_cm"] == pytest.approx(np.median(truth[:, 2]), rel=0.10)
    bunches = pq.read_table(processed / "bunches.parquet").to_pylist()
    assert len(bunches) == row["bunches"]
    assert all(b["latitude"] is not None and abs(b["latitude"] - 46.0683) < 0.001 for b in bunches)
    assert all(0.9 < b["distance_m"] < 1.1 for b in bunches)  # the bunches, not the leaves behind them
    assert "| row-1 |" in out  # the yield table printed, with the truth beside it
