"""Interoperability: our annotated.mcap read by the TypeScript reference reader (@mcap/core under node) and
by rosbags (its low-level rosbag2 Reader with types registered from the file's definitions, and AnyReader).

The node part needs ``node`` and ``tests/interop/node_modules`` (``cd tests/interop && npm ci``; the CI
runs it) and is skipped, with the reason, without them. The rosbags part always runs.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.pipeline.process import ProcessOptions, ProcessSummary, process_recording
from converters.recording import sequence_to_recording

INTEROP = Path(__file__).resolve().parents[1] / "interop"
SCRIPT = INTEROP / "read_mcap.mjs"
ANNOTATIONS_TYPE = "foxglove_msgs/msg/ImageAnnotations"
TRACKS_TYPE = "vision_msgs/msg/Detection2DArray"
IMAGE_TOPIC = "/camera/color/image_raw/compressed"
DETECTIONS_TOPIC = "/camera/detections"
ANNOTATIONS_TOPIC = f"{IMAGE_TOPIC}/agrisort/annotations"
TRACKS_TOPIC = f"{IMAGE_TOPIC}/agrisort/tracks"
COUNT_TOPIC = f"{IMAGE_TOPIC}/agrisort/track_count"
COUNT_TYPE = "std_msgs/msg/UInt32"
FRAMES = 12
LINE_LOOP = 2  # foxglove_msgs/PointsAnnotation.LINE_LOOP
LABEL = re.compile(r"#(\d+)(?: \(coasting\))?")  # a track's id label


@dataclass
class Annotated:
    compression: str
    source: Path
    path: Path
    summary: ProcessSummary


def _with_extras(src: Path, out: Path) -> None:
    """Copy an MCAP into lz4 chunks, adding an attachment and two metadata records."""
    with src.open("rb") as fh, out.open("wb") as oh:
        reader = make_reader(fh)
        writer = Writer(oh, chunk_size=32 * 1024, compression=CompressionType.LZ4)
        writer.start(profile="ros2", library="test_interop")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0)
                )
            writer.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        writer.add_attachment(5, 6, "calibration.yaml", "application/x-yaml", b"camera_matrix: [1, 0, 0]\n")
        writer.add_metadata("robot", {"name": "vine-1", "row": "7"})
        writer.add_metadata("weather", {"sky": "clear"})
        writer.finish()


@pytest.fixture(scope="module", params=["zstd", "lz4"])
def annotated(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Annotated:
    """A rendered recording with JPEG images and detections, processed end to end."""
    compression: str = request.param
    root = tmp_path_factory.mktemp(f"interop_{compression}")
    seq = render_demo(root / "seq", DemoSpec(frames=FRAMES, width=320, height=180, bunches=6))
    if compression == "zstd":
        source = root / "field.mcap"
        sequence_to_recording(seq, source, compression="zstd", chunk_size=64 * 1024)
    else:
        plain = root / "plain.mcap"
        sequence_to_recording(seq, plain)
        source = root / "field.mcap"
        _with_extras(plain, source)
    summary = process_recording(source, root / "out", ProcessOptions())
    path = root / "out" / "field" / "annotated.mcap"
    assert path.is_file()
    return Annotated(compression, source, path, summary)


def python_view(path: Path) -> dict[str, Any]:
    """What the mcap package's own reader sees, in read_mcap.mjs's terms."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None
        counts: Counter[str] = Counter()
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        first_annotation: dict[str, int] = {}
        for _schema, channel, msg in reader.iter_messages(log_time_order=True):
            counts[channel.topic] += 1
            if channel.topic not in first:
                first[channel.topic] = msg.log_time
                if channel.topic.endswith("/agrisort/annotations"):
                    first_annotation[channel.topic] = len(msg.data)
            last[channel.topic] = msg.log_time
        metadata = [{"name": m.name, "keys": sorted(m.metadata)} for m in reader.iter_metadata()]
        attachments = [
            {"name": a.name, "mediaType": a.media_type, "bytes": len(a.data)}
            for a in reader.iter_attachments()
        ]
    return {
        "profile": header.profile,
        "schemas": sorted(
            (
                {"id": s.id, "name": s.name, "encoding": s.encoding, "bytes": len(s.data)}
                for s in summary.schemas.values()
            ),
            key=lambda s: s["id"],
        ),
        "channels": sorted(
            (
                {
                    "id": c.id,
                    "topic": c.topic,
                    "messageEncoding": c.message_encoding,
                    "schemaId": c.schema_id,
                    "schemaName": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                }
                for c in summary.channels.values()
            ),
            key=lambda c: c["id"],
        ),
        "chunks": len(summary.chunk_indexes),
        "compressions": sorted({c.compression for c in summary.chunk_indexes}),
        "counts": dict(counts),
        "firstLogTime": first,
        "lastLogTime": last,
        "firstAnnotationBytes": first_annotation,
        "metadata": metadata,
        "attachments": attachments,
    }


def _node_skip_reason() -> str | None:
    if shutil.which("node") is None:
        return "node is not installed: the @mcap/core interoperability check needs Node.js (>= 18)"
    if not (INTEROP / "node_modules" / "@mcap" / "core").is_dir():
        return f"{INTEROP}/node_modules is absent: run `cd tests/interop && npm ci` (the CI does)"
    return None


def read_with_node(path: Path) -> dict[str, Any]:
    reason = _node_skip_reason()
    if reason is not None:
        pytest.skip(reason)
    run = subprocess.run(
        ["node", str(SCRIPT), str(path)],
        cwd=INTEROP,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert run.returncode == 0, f"@mcap/core could not read {path}:\n{run.stderr}"
    result: dict[str, Any] = json.loads(run.stdout)
    return result


def test_typescript_reference_reader_reads_annotated_mcap(annotated: Annotated) -> None:
    ts = read_with_node(annotated.path)
    py = python_view(annotated.path)

    assert ts["profile"] == py["profile"] == "ros2"
    assert ts["schemas"] == py["schemas"]
    assert ts["channels"] == py["channels"]
    by_name = {s["name"]: s for s in ts["schemas"]}
    for name in (ANNOTATIONS_TYPE, TRACKS_TYPE, COUNT_TYPE, "sensor_msgs/msg/CompressedImage"):
        assert by_name[name]["encoding"] == "ros2msg", name
        assert by_name[name]["bytes"] > 0, f"{name} has an empty definition"
    assert {c["messageEncoding"] for c in ts["channels"]} == {"cdr"}
    topics = {c["topic"]: c["schemaName"] for c in ts["channels"]}
    assert topics == {
        IMAGE_TOPIC: "sensor_msgs/msg/CompressedImage",
        DETECTIONS_TOPIC: TRACKS_TYPE,
        ANNOTATIONS_TOPIC: ANNOTATIONS_TYPE,
        TRACKS_TOPIC: TRACKS_TYPE,
        COUNT_TOPIC: COUNT_TYPE,
    }

    # the messages: the same per topic through both readers, one of each output message per frame
    assert ts["counts"] == py["counts"]
    assert ts["counts"] == {
        IMAGE_TOPIC: FRAMES,
        DETECTIONS_TOPIC: FRAMES,
        ANNOTATIONS_TOPIC: FRAMES,
        TRACKS_TOPIC: FRAMES,
        COUNT_TOPIC: FRAMES,
    }
    assert ts["messageCount"] == sum(py["counts"].values()) == annotated.summary.messages_written
    assert ts["statisticsMessageCount"] == str(ts["messageCount"])
    assert ts["logTimeOrdered"] is True
    assert {k: int(v) for k, v in ts["firstLogTime"].items()} == py["firstLogTime"]
    assert {k: int(v) for k, v in ts["lastLogTime"].items()} == py["lastLogTime"]
    assert ts["firstLogTime"][ANNOTATIONS_TOPIC] == ts["firstLogTime"][IMAGE_TOPIC]
    assert ts["lastLogTime"][ANNOTATIONS_TOPIC] == ts["lastLogTime"][IMAGE_TOPIC]
    assert ts["firstAnnotationBytes"] == py["firstAnnotationBytes"]
    assert ts["firstAnnotationBytes"][ANNOTATIONS_TOPIC] > 8

    # chunks compressed as the input was; metadata and attachments copied
    assert ts["chunks"] == py["chunks"] >= 1
    assert ts["compressions"] == py["compressions"] == [annotated.compression]
    assert ts["metadata"] == py["metadata"]
    assert ts["attachments"] == py["attachments"]
    if annotated.compression == "lz4":
        assert [m["name"] for m in ts["metadata"]] == ["robot", "weather"]
        assert [a["name"] for a in ts["attachments"]] == ["calibration.yaml"]

    # the streaming reader parses the whole file, record by record, with CRCs checked
    stream = ts["stream"]
    assert stream["done"] is True
    assert stream["bytesRemaining"] == 0
    assert stream["counts"] == py["counts"]
    assert stream["records"]["Header"] == stream["records"]["Footer"] == 1
    assert stream["records"].get("Attachment", 0) == len(py["attachments"])
    assert stream["records"].get("Metadata", 0) == len(py["metadata"])


def test_node_script_rejects_a_damaged_file(annotated: Annotated, tmp_path: Path) -> None:
    """The node check is not vacuous: @mcap/core fails on a file whose chunk data is damaged."""
    data = bytearray(annotated.path.read_bytes())
    with annotated.path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[0]
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    if (reason := _node_skip_reason()) is not None:
        pytest.skip(reason)
    run = subprocess.run(
        ["node", str(SCRIPT), str(damaged)], cwd=INTEROP, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 1, run.stdout
    assert "read_mcap.mjs:" in run.stderr


def _stamp(msg: Any) -> int:
    return int(msg.sec) * 1_000_000_000 + int(msg.nanosec)


def test_rosbags_reads_and_deserialises_every_message(annotated: Annotated) -> None:
    py = python_view(annotated.path)
    store = get_typestore(Stores.EMPTY)
    counts: Counter[str] = Counter()
    image_stamps: dict[int, int] = {}  # log time -> header stamp
    annotations: dict[int, Any] = {}
    tracks: dict[int, Any] = {}
    track_counts: dict[int, int] = {}
    with Rosbag2Reader(annotated.path) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(py["counts"])
        for conn in reader.connections:
            assert conn.ext.serialization_format == "cdr"  # type: ignore[union-attr]
            assert conn.msgdef.data, f"{conn.topic}: no message definition in the file"
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        assert conns[ANNOTATIONS_TOPIC].msgtype == ANNOTATIONS_TYPE
        assert conns[TRACKS_TOPIC].msgtype == TRACKS_TYPE
        assert conns[COUNT_TOPIC].msgtype == COUNT_TYPE
        for conn, log_time, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)  # every message, ours and the copied ones
            counts[conn.topic] += 1
            if conn.topic == IMAGE_TOPIC:
                image_stamps[log_time] = _stamp(msg.header.stamp)
            elif conn.topic == ANNOTATIONS_TOPIC:
                annotations[log_time] = msg
            elif conn.topic == TRACKS_TOPIC:
                tracks[log_time] = msg
            elif conn.topic == COUNT_TOPIC:
                track_counts[log_time] = msg.data
    assert dict(counts) == py["counts"]

    # one annotation, tracks and count message per image, logged at its log time, stamped with its stamp
    assert set(annotations) == set(tracks) == set(track_counts) == set(image_stamps)
    published: set[tuple[int, str]] = set()
    for log_time, ann in annotations.items():
        stamp = image_stamps[log_time]
        assert len(ann.points) == len(ann.texts), "a box outline and an id label per track"
        for box in ann.points:
            assert box.type == LINE_LOOP and len(box.points) == 4
            assert _stamp(box.timestamp) == stamp
        ids = []
        for label in ann.texts:
            match = LABEL.fullmatch(label.text)
            assert match, f"label {label.text!r}"
            ids.append(match.group(1))
            assert _stamp(label.timestamp) == stamp
        assert track_counts[log_time] == len(ids)
        trk = tracks[log_time]
        assert _stamp(trk.header.stamp) == stamp
        assert sorted(d.id for d in trk.detections) == sorted(ids)
        for det in trk.detections:
            assert det.id.isdigit()
            assert det.bbox.size_x > 0 and det.bbox.size_y > 0
        published.update((stamp, d.id) for d in trk.detections)
    assert published, "no tracks at all: the check would be vacuous"
    # the published tracks are the rows of tracks.parquet, the boxes backfilled into earlier frames
    # once their track was confirmed included
    rows = pq.read_table(annotated.path.parent / "tracks.parquet").to_pylist()
    table = {(r["stamp_ns"], str(r["track_id"])) for r in rows}
    assert published == table


def test_rosbags_anyreader_reads_annotated_mcap(annotated: Annotated) -> None:
    """rosbags' high-level reader (which refuses json/protobuf channels) accepts and decodes the file."""
    counts: Counter[str] = Counter()
    with AnyReader([annotated.path]) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
    assert counts == Counter(python_view(annotated.path)["counts"])
