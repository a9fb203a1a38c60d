"""What a newcomer opens in Foxglove: the annotated recording read back with the real readers holds every box
of tracks.parquet (those backfilled into earlier frames included), a per-frame track count, and the output
folder's ``foxglove-layout.json`` names only topics the recording has."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from recordings import FRAMES, SPEC, render
from rosbags.highlevel import AnyReader

from agrisort_logs.pipeline.process import ProcessOptions, ProcessSummary, process_recording
from agrisort_logs.write import foxglove_layout
from agrisort_logs.write.outputs import CameraTopics
from converters.recording import sequence_to_recording
from tracker import TrackerConfig

Boxes = set[tuple[int, int]]  # (header stamp, track id)


@pytest.fixture(scope="module")
def row_mcap(demo_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo row as an MCAP with a detections topic (a U-turn: tracks confirmed late, stitched)."""
    root = tmp_path_factory.mktemp("row")
    return sequence_to_recording(demo_seq, root / "row.mcap", detections_latency_ns=20_000_000).path


def _process(rec: Path, out: Path, config: TrackerConfig | None = None) -> tuple[ProcessSummary, Path]:
    opts = ProcessOptions() if config is None else ProcessOptions(config=config)
    summary = process_recording(rec, out, opts)
    return summary, Path(summary.outputs["summary"]).parent


def _table(folder: Path) -> tuple[Boxes, Counter[int]]:
    """tracks.parquet's (stamp, id) boxes, and its rows per stamp."""
    t = pq.read_table(folder / "tracks.parquet").to_pydict()
    keys = list(zip(t["stamp_ns"], t["track_id"], strict=True))
    assert len(set(keys)) == len(keys)  # one box per track and frame
    return set(keys), Counter(t["stamp_ns"])


def _stamp(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _annotated(path: Path, image_topic: str) -> dict[str, Any]:
    """The camera's output topics of annotated.mcap, decoded by mcap's reader with mcap_ros2's decoder."""
    cam = CameraTopics(image_topic)
    boxes: Boxes = set()
    drawn: dict[int, int] = {}  # log time -> boxes drawn
    labelled: dict[int, int] = {}  # log time -> ids labelled
    counts: dict[int, int] = {}  # log time -> track_count.data
    stamps: dict[int, int] = {}  # log time -> the tracks message's stamp
    schemas: dict[str, str] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=[cam.annotations, cam.tracks, cam.track_count]
        ):
            assert schema is not None
            schemas[channel.topic] = schema.name
            t = message.log_time
            if channel.topic == cam.tracks:
                stamps[t] = _stamp(decoded.header.stamp)
                boxes |= {(stamps[t], int(d.id)) for d in decoded.detections}
            elif channel.topic == cam.annotations:
                drawn[t], labelled[t] = len(decoded.points), len(decoded.texts)
            else:
                assert t not in counts  # one count per frame
                counts[t] = decoded.data
    return {
        "boxes": boxes,
        "drawn": drawn,
        "labelled": labelled,
        "counts": counts,
        "stamps": stamps,
        "schemas": schemas,
    }


def _check_annotated(summary: ProcessSummary, folder: Path) -> dict[str, Any]:
    """The annotated topics hold exactly tracks.parquet's boxes, and the count is each frame's number."""
    cam = summary.cameras[0]
    got = _annotated(folder / "annotated.mcap", cam.image_topic)
    assert got["schemas"] == {
        cam.annotations_topic: "foxglove_msgs/msg/ImageAnnotations",
        cam.tracks_topic: "vision_msgs/msg/Detection2DArray",
        cam.track_count_topic: "std_msgs/msg/UInt32",
    }
    boxes, per_stamp = _table(folder)
    assert got["boxes"] == boxes and boxes
    # one count per tracked frame, logged with that frame's annotations, the number of boxes drawn
    assert set(got["counts"]) == set(got["drawn"]) == set(got["stamps"])
    assert len(got["counts"]) == cam.frames_decoded
    assert got["counts"] == got["drawn"] == got["labelled"]
    assert {got["stamps"][t]: n for t, n in got["counts"].items() if n} == dict(per_stamp)
    assert sum(got["counts"].values()) == cam.track_rows
    return got


@pytest.mark.slow
def test_backfilled_boxes_are_in_the_frames_they_belong_to(row_mcap: Path, tmp_path: Path) -> None:
    """Default preset: tracks confirmed after a few frames, their earlier boxes drawn in those frames.

    World memory is off so that the row's U-turn leaves tracklets for stitching to join (with it, the
    default re-finds those bunches online): the backfilled boxes must carry the final, stitched ids."""
    no_memory = TrackerConfig.preset("default", world_memory=False)
    summary, folder = _process(row_mcap, tmp_path / "out", no_memory)
    assert summary.cameras[0].merges  # stitched: final ids, the same in the table and the topics
    _check_annotated(summary, folder)


@pytest.mark.slow
def test_backfill_without_stitching_still_places_the_boxes(row_mcap: Path, tmp_path: Path) -> None:
    """A causal tracker that backfills (offline_stitch off): the ids stay, the boxes go where they belong."""
    config = TrackerConfig.preset("default", offline_stitch=False)
    summary, folder = _process(row_mcap, tmp_path / "out", config)
    cam = summary.cameras[0]
    assert cam.merges == [] and cam.tracks == cam.tracks_before_stitching
    _check_annotated(summary, folder)


@pytest.mark.slow
def test_the_paper_preset_counts_its_tracks(row_mcap: Path, tmp_path: Path) -> None:
    """No backfill, no held replay: the messages are written as the frames are tracked."""
    summary, folder = _process(row_mcap, tmp_path / "out", TrackerConfig.preset("paper"))
    assert "stitch" not in summary.timings_s
    _check_annotated(summary, folder)


@pytest.mark.slow
def test_ros1_bag_has_a_ros1_count_topic(tmp_path: Path) -> None:
    """A ROS 1 bag's annotated.bag: std_msgs/UInt32 with its ROS 1 md5, one per frame, rosbags reads it."""
    seq = render(tmp_path / "seq", SPEC)
    rec = sequence_to_recording(seq, tmp_path / "rec.bag", fmt="ros1").path
    summary, folder = _process(rec, tmp_path / "out")
    cam = summary.cameras[0]
    counts: dict[int, int] = {}
    tracks: dict[int, int] = {}
    with AnyReader([folder / "annotated.bag"]) as r:
        conns = [c for c in r.connections if c.topic in (cam.track_count_topic, cam.tracks_topic)]
        (count_conn,) = [c for c in conns if c.topic == cam.track_count_topic]
        assert count_conn.msgtype == "std_msgs/msg/UInt32"  # rosbags' name of the bag's std_msgs/UInt32
        assert count_conn.digest == "304a39449588c7f8ce2df6e8001c5fce"  # ROS 1's md5 of uint32 data
        for c, t, raw in r.messages(connections=conns):
            msg: Any = r.deserialize(raw, c.msgtype)
            if c.topic == cam.track_count_topic:
                counts[t] = msg.data
            else:
                tracks[t] = len(msg.detections)
    assert counts == tracks and len(counts) == cam.frames_decoded == FRAMES
    assert sum(counts.values()) == cam.track_rows > 0
    layout = json.loads((folder / "foxglove-layout.json").read_text(encoding="utf-8"))
    assert layout["configById"]["Image!agrisort"]["imageMode"]["imageTopic"] == cam.image_topic


# ----------------------------------------------------------------------------------------------------------
# foxglove-layout.json
# ----------------------------------------------------------------------------------------------------------


def _tree_ids(node: Any) -> list[str]:
    """The panel ids of a mosaic tree (a leaf is a panel id)."""
    if isinstance(node, str):
        return [node]
    assert set(node) == {"first", "second", "direction", "splitPercentage"}
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return _tree_ids(node["first"]) + _tree_ids(node["second"])


def _named_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout names: image topics, annotation topics, and the plotted paths' topics."""
    topics = set()
    for panel, config in layout["configById"].items():
        if panel.startswith("Image!"):
            mode = config["imageMode"]
            topics.add(mode["imageTopic"])
            topics |= set(mode["annotations"])
        elif panel.startswith("Plot!"):
            for path in config["paths"]:
                topic, field = path["value"].rsplit(".", 1)
                assert field == "data" and path["enabled"] and path["timestampMethod"] == "receiveTime"
                topics.add(topic)
    return topics


@pytest.mark.slow
def test_the_output_folder_has_a_foxglove_layout_of_its_topics(row_mcap: Path, tmp_path: Path) -> None:
    summary, folder = _process(row_mcap, tmp_path / "out")
    path = folder / "foxglove-layout.json"
    assert summary.outputs["foxglove_layout"] == str(path)
    assert json.loads((folder / "summary.json").read_text())["outputs"]["foxglove_layout"] == str(path)
    layout = json.loads(path.read_text(encoding="utf-8"))
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    assert layout["globalVariables"] == layout["userNodes"] == {} and layout["playbackConfig"] == {"speed": 1}
    ids = _tree_ids(layout["layout"])
    assert sorted(ids) == sorted(layout["configById"]) and len(set(ids)) == len(ids)

    cam = summary.cameras[0]
    image = layout["configById"]["Image!agrisort"]["imageMode"]
    assert image == {"imageTopic": cam.image_topic, "annotations": {cam.annotations_topic: {"visible": True}}}
    assert layout["configById"]["Plot!agrisort"]["paths"] == [
        {
            "value": f"{cam.track_count_topic}.data",
            "enabled": True,
            "timestampMethod": "receiveTime",
            "label": "tracks in view",
        }
    ]
    with (folder / "annotated.mcap").open("rb") as fh:
        file_summary = make_reader(fh).get_summary()
    assert file_summary is not None
    topics = {c.topic for c in file_summary.channels.values()}
    assert _named_topics(layout) <= topics
    assert not list(folder.parent.glob(".*"))  # staged and installed with the rest: nothing left beside


def test_a_layout_shows_every_camera() -> None:
    cams = [CameraTopics("/left/image/compressed"), CameraTopics("/right/image/compressed/")]
    layout = foxglove_layout(cams)
    images = [p for p in _tree_ids(layout["layout"]) if p.startswith("Image!")]
    assert [layout["configById"][p]["imageMode"]["imageTopic"] for p in images] == [
        c.image_topic for c in cams
    ]
    assert _named_topics(layout) == {
        "/left/image/compressed",
        "/left/image/compressed/agrisort/annotations",
        "/left/image/compressed/agrisort/track_count",
        "/right/image/compressed/",
        "/right/image/compressed/agrisort/annotations",
        "/right/image/compressed/agrisort/track_count",
    }
    paths = layout["configById"]["Plot!agrisort"]["paths"]
    assert [p["label"] for p in paths] == ["tracks in view", "tracks in view (/right/image/compressed/)"]
    with pytest.raises(ValueError, match="at least one camera"):
        foxglove_layout([])
