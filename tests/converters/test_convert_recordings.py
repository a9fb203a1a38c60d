"""convert_recording: ROS 1 bags <-> ROS 2 MCAP (file or bag folder), on the real bags in ../shared/recordings
and on recordings the converters wrote, read back with rosbags' AnyReader and the mcap library (not the
project's readers)."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import SHARED
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.convert import convert as rosbags_convert
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability

from agrisort_logs.errors import RecordingError
from converters.bags import convert_recording
from converters.errors import ConversionError, RecordingConversionError
from converters.recording import sequence_to_recording

RECORDINGS = SHARED / "recordings"
ROS1_BAGS = ["duckietown_compressed_image.bag", "ros_numpy_test.bag", "rosbag2_test_bag.bag"]
ROS2_BAGS = ["talker_mcap", "talker_db3", "cdr_test", "ros_numpy_ros2", "schema_without_msg_infix.mcap"]
needs_shared = pytest.mark.skipif(not RECORDINGS.is_dir(), reason="../shared/recordings is absent")


def _tree_hash(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted([path] if path.is_file() else path.rglob("*")):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def _plain(value: Any) -> Any:
    """A message decoded by rosbags or mcap_ros2 as plain values, without ROS 1's Header.seq."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if dataclasses.is_dataclass(value):  # rosbags (constants are class variables, not fields)
        names: Any = [f.name for f in dataclasses.fields(value)]
    else:  # mcap_ros2
        names = getattr(value, "__slots__", None)
    if names is not None and not isinstance(value, str):
        # constants are not data; the member ROS 2 gives an empty message is one byte of padding
        keep = [k for k in names if not k.startswith("_") and not k.isupper()]
        fields = {k: _plain(getattr(value, k)) for k in keep if k != "structure_needs_at_least_one_member"}
        if type(value).__name__.endswith("Header"):
            fields.pop("seq", None)
        for k, v in fields.items():  # ROS 2's byte is unsigned, ROS 1's signed: the same byte reads 255, -1
            if "byte" in k:
                fields[k] = [b % 256 for b in v] if isinstance(v, list) else v % 256
        return fields
    return value


def _read_mcap(path: Path) -> dict[str, Any]:
    """The same as :func:`_read`, by the mcap library's reader (rosbags reads no message of some of these)."""
    types: dict[str, str] = {}
    times: dict[str, list[int]] = {}
    decoded: dict[str, list[Any]] = {}
    latched: dict[str, bool] = {}
    for file in sorted(path.glob("*.mcap")) if path.is_dir() else [path]:
        with file.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            assert summary is not None
            for ch in summary.channels.values():
                name = summary.schemas[ch.schema_id].name
                types[ch.topic] = name if "/msg/" in name or "/srv/" in name else name.replace("/", "/msg/")
                times.setdefault(ch.topic, [])
                decoded.setdefault(ch.topic, [])
                latched[ch.topic] = "durability: 1" in ch.metadata.get("offered_qos_profiles", "")
            for _, ch, msg, obj in reader.iter_decoded_messages(log_time_order=True):
                times[ch.topic].append(msg.log_time)
                decoded[ch.topic].append(_plain(obj))
    return {"types": types, "times": times, "decoded": decoded, "latched": latched}


def _read(path: Path) -> dict[str, Any]:
    """Topics, types, per-topic log times and decoded messages, by rosbags' AnyReader."""
    paths = [path]
    with AnyReader(paths) as r:
        conns = {c.topic: c for c in r.connections}
        times: dict[str, list[int]] = {t: [] for t in conns}
        decoded: dict[str, list[Any]] = {t: [] for t in conns}
        for conn, t, raw in r.messages():
            times[conn.topic].append(t)
            decoded[conn.topic].append(_plain(r.deserialize(raw, conn.msgtype)))
        return {
            "types": {t: c.msgtype for t, c in conns.items()},
            "times": times,
            "decoded": decoded,
            "latched": {
                t: (
                    c.ext.latching == 1
                    if hasattr(c.ext, "latching")
                    else any(
                        q.durability == QosDurability.TRANSIENT_LOCAL for q in c.ext.offered_qos_profiles
                    )
                )
                for t, c in conns.items()
            },
        }


def _same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a["types"] == b["types"]
    assert {t: len(v) for t, v in a["times"].items()} == {t: len(v) for t, v in b["times"].items()}
    assert a["times"] == b["times"]
    assert a["decoded"] == b["decoded"]


@needs_shared
@pytest.mark.parametrize("name", ROS1_BAGS)
@pytest.mark.slow
def test_ros1_bag_to_mcap_and_back(tmp_path: Path, name: str) -> None:
    src = RECORDINGS / "ros1" / name
    before = _tree_hash(src)
    mcap = convert_recording(src, tmp_path / "x.mcap", "mcap")
    back = convert_recording(mcap.path, tmp_path / "back.bag", "ros1")
    original = _read(src)
    _same(original, _read(mcap.path))
    _same(original, _read(back.path))
    assert mcap.messages == back.messages == sum(len(v) for v in original["times"].values())
    assert _tree_hash(src) == before  # the input is only read


@needs_shared
@pytest.mark.parametrize("name", ROS1_BAGS)
def test_ros1_bag_to_mcap_matches_rosbags_convert(tmp_path: Path, name: str) -> None:
    """The messages are byte for byte those rosbags-convert writes (in a ROS 2 bag folder)."""
    src = RECORDINGS / "ros1" / name
    ours = convert_recording(src, tmp_path / "ours", "ros2-mcap")
    theirs = tmp_path / "theirs"
    rosbags_convert([src], theirs, "mcap", 8, None, "file", None, None, [], [], [], [])

    def raw(path: Path) -> Counter[tuple[str, str, int, bytes]]:
        with AnyReader([path]) as r:
            return Counter((c.topic, c.msgtype, t, bytes(d)) for c, t, d in r.messages())

    assert raw(ours.path) == raw(theirs)


@needs_shared
@pytest.mark.parametrize("name", ROS2_BAGS)
@pytest.mark.slow
def test_ros2_recording_to_bag_and_back(tmp_path: Path, name: str) -> None:
    src = RECORDINGS / "ros2" / name
    bag = convert_recording(src, tmp_path / "x.bag", "ros1")
    back = convert_recording(bag.path, tmp_path / "back.mcap", "mcap")
    folder = convert_recording(bag.path, tmp_path / "back_db3", "ros2-db3")
    # talker_db3's message_definitions table holds placeholders: it is compared with its MCAP twin
    original = _read_mcap(RECORDINGS / "ros2" / ("talker_mcap" if name == "talker_db3" else name))
    for out in (bag.path, back.path, folder.path):
        _same(original, _read(out))


@needs_shared
def test_latched_topics_stay_latched(tmp_path: Path) -> None:
    src = RECORDINGS / "ros2" / "talker_mcap"  # /rosout is offered transient-local
    bag = convert_recording(src, tmp_path / "x.bag", "ros1")
    back = convert_recording(bag.path, tmp_path / "back", "ros2-mcap")
    assert _read_mcap(src)["latched"] == {"/rosout": True, "/parameter_events": False, "/topic": False}
    for out in (bag.path, back.path):
        assert _read(out)["latched"] == {"/rosout": True, "/parameter_events": False, "/topic": False}


@needs_shared
def test_service_events_convert_between_ros2_formats_and_are_left_out_of_a_bag(tmp_path: Path) -> None:
    src = RECORDINGS / "ros2" / "service_events"
    folder = convert_recording(src, tmp_path / "copy", "ros2-mcap")
    assert folder.topics == 5 and folder.messages == 10
    bag = convert_recording(src, tmp_path / "x.bag", "ros1")
    assert sorted(bag.skipped) == ["/test_service1/_service_event", "/test_service2/_service_event"]
    assert bag.messages == 2


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2-mcap"])
@pytest.mark.slow
def test_converter_written_recordings_round_trip(tmp_path: Path, demo_seq: Path, fmt: str) -> None:
    """A recording written by sequence_to_recording (images + detections) survives ROS 1 <-> ROS 2."""
    src = sequence_to_recording(
        demo_seq,
        tmp_path / ("src.bag" if fmt == "ros1" else "src.mcap"),
        fmt="ros1" if fmt == "ros1" else "mcap",
        max_frames=8,
    ).path
    other = "mcap" if fmt == "ros1" else "ros1"
    there = convert_recording(src, tmp_path / ("there.mcap" if other == "mcap" else "there.bag"), other)
    again = convert_recording(there.path, tmp_path / "again", "ros2-mcap")
    original = _read(src)
    assert original["types"] == {
        "/camera/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/camera/detections": "vision_msgs/msg/Detection2DArray",
    }
    _same(original, _read(there.path))
    _same(original, _read(again.path))
    image = original["decoded"]["/camera/color/image_raw/compressed"][3]
    assert image == _read(again.path)["decoded"]["/camera/color/image_raw/compressed"][3]
    assert image["header"]["stamp"]["sec"] > 0 and image["format"] == "jpeg"


def test_a_bad_message_leaves_no_output(tmp_path: Path, demo_seq: Path) -> None:
    src = sequence_to_recording(demo_seq, tmp_path / "src.bag", fmt="ros1", max_frames=3).path
    data = bytearray(src.read_bytes())
    marker = data.find(b"jpeg")  # the first image's format field: corrupt the length before it
    data[marker - 4 : marker] = b"\xff\xff\xff\x7f"
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises((RecordingConversionError, RecordingError)):
        convert_recording(bad, tmp_path / "out.mcap", "mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bag", "src.bag"]


def test_refusals(tmp_path: Path, demo_seq: Path) -> None:
    src = sequence_to_recording(demo_seq, tmp_path / "src.mcap", max_frames=2).path
    with pytest.raises(ConversionError, match="is the input"):
        convert_recording(src, src, "mcap")
    with pytest.raises(ConversionError, match="not available"):
        convert_recording(src, tmp_path / "x.bag", "ros1", compression="zstd")
    with pytest.raises(ConversionError, match="unknown recording format"):
        convert_recording(src, tmp_path / "x", "ros3")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ConversionError, match="not a ROS 2 bag"):
        convert_recording(src, tmp_path / "mine", "ros2-mcap")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    with pytest.raises(RecordingError):
        convert_recording(tmp_path / "missing.bag", tmp_path / "y.mcap", "mcap")


def test_excluded_topics_and_compression(tmp_path: Path, demo_seq: Path) -> None:
    src = sequence_to_recording(demo_seq, tmp_path / "src.mcap", max_frames=4).path
    out = convert_recording(
        src, tmp_path / "x.bag", "ros1", compression="lz4", exclude_topics=["/camera/detections"]
    )
    assert out.topics == 1 and out.messages == 4 and out.skipped == {"/camera/detections": "excluded"}
    assert list(_read(out.path)["types"]) == ["/camera/color/image_raw/compressed"]
    shutil.rmtree(tmp_path / "x.bag", ignore_errors=True)
