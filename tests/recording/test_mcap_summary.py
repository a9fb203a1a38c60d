"""What a recording holds, when its summary leaves something out or gets it wrong; one row per topic.

MCAP files are written with the ``mcap`` package's writer without Statistics, without message indexes,
without the summary's schemas, or with a Statistics record patched to a start time no message has (as
rosbag2's writer left in its test files); ROS 1 bags with several connections on a topic with ``rosbags``.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import pytest
from mcap.writer import IndexType, Writer
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_typestore

from agrisort_logs.cli import main
from agrisort_logs.recording.opening import open_recording

TIMES = [5_000, 1_000, 3_000, 9_000, 7_000]  # log times, not in order, over three chunks


def _write(path: Path, **options: object) -> Path:
    """Two topics (one schemaless), their messages over three chunks."""
    with path.open("wb") as fh:
        w = Writer(fh, chunk_size=64, **options)  # type: ignore[arg-type]
        w.start(profile="", library="test")
        sid = w.register_schema("pkg/Thing", "jsonschema", b"{}")
        a = w.register_channel("/things", "json", sid)
        b = w.register_channel("/text", "text", 0)
        for i, t in enumerate(TIMES):
            w.add_message(a, t, b"{" + b"x" * 40 + b"}", t, sequence=i)
        w.add_message(b, 4_000, b"hello" * 10, 4_000)
        w.finish()
    return path


def _inspect(path: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, object]:
    capsys.readouterr()
    assert main(["inspect", "--json", str(path)]) == 0
    report: dict[str, object] = json.loads(capsys.readouterr().out)
    return report


def _rows(report: dict[str, object]) -> dict[str, tuple[str, int]]:
    topics = report["topics"]
    assert isinstance(topics, list)
    return {t["topic"]: (t["msgtype"], t["count"]) for t in topics}


@pytest.mark.parametrize(
    ("options", "sections"),
    [
        ({}, ["schemas", "channels", "chunk indexes", "statistics", "summary offsets"]),
        ({"use_statistics": False}, ["schemas", "channels", "chunk indexes", "summary offsets"]),
        (
            {"use_statistics": False, "index_types": IndexType.CHUNK},
            ["schemas", "channels", "chunk indexes", "summary offsets"],
        ),
        ({"repeat_schemas": False}, ["channels", "chunk indexes", "statistics", "summary offsets"]),
        (
            {"repeat_schemas": False, "use_statistics": False, "index_types": IndexType.CHUNK},
            ["channels", "chunk indexes", "summary offsets"],
        ),
    ],
    ids=["whole", "no-statistics", "no-statistics-no-message-index", "no-schemas", "chunk-index-only"],
)
def test_counts_types_and_times_come_from_the_messages(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], options: dict[str, object], sections: list[str]
) -> None:
    path = _write(tmp_path / "a.mcap", **options)
    with open_recording(path) as rec:
        assert rec.indexed  # type: ignore[attr-defined]
        assert len(rec._files[0].chunk_indexes) >= 3  # type: ignore[attr-defined]
        assert [m.log_time for m in rec.messages()] == sorted([*TIMES, 4_000])
    report = _inspect(path, capsys)
    assert _rows(report) == {"/things": ("pkg/msg/Thing", 5), "/text": ("", 1)}
    assert (report["start_ns"], report["end_ns"]) == (1_000, 9_000)
    assert report["summary_sections"] == sections
    assert report["damage"] == []


def _patch_statistics_start(path: Path, start: int) -> None:
    """Rewrite the Statistics record's message_start_time (and the summary CRC) in place."""
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 29
    _op, _len, summary_start, _offsets, _crc = struct.unpack_from("<BQQQI", data, footer)
    pos = summary_start
    while pos < footer:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x0B:  # Statistics: message_count u64, 4 counts u16 u32 u32 u32, then start time
            struct.pack_into("<Q", data, pos + 9 + 8 + 2 + 4 + 4 + 4, start)
        pos += 9 + length
    crc = zlib.crc32(bytes(data[footer : footer + 25]), zlib.crc32(bytes(data[summary_start:footer])))
    struct.pack_into("<I", data, footer + 25, crc)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("index", [IndexType.ALL, IndexType.CHUNK], ids=["message-index", "chunk-index-only"])
def test_a_statistics_start_time_no_message_has_is_not_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], index: IndexType
) -> None:
    path = _write(tmp_path / "a.mcap", index_types=index)
    _patch_statistics_start(path, 2_000)  # what rosbag2's writer left: later than the first message
    report = _inspect(path, capsys)
    assert (report["start_ns"], report["end_ns"]) == (1_000, 9_000)
    assert report["damage"] == []


def test_a_topic_is_one_row_whatever_its_connections(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    string = "std_msgs/msg/String"
    bag = tmp_path / "rosout.bag"
    with Ros1Writer(bag) as writer:
        conns = [
            writer.add_connection("/rosout", string, typestore=store, callerid=f"/node{i}") for i in range(3)
        ]
        other = writer.add_connection("/chatter", string, typestore=store)
        data = bytes(store.serialize_ros1(store.types[string](data="hi"), string))
        for i, n in enumerate([8, 1, 1]):
            for k in range(n):
                writer.write(conns[i], 1_000 + 10 * k + i, data)
        writer.write(other, 2_000, data)
    report = _inspect(bag, capsys)
    topics = report["topics"]
    assert isinstance(topics, list)
    assert [(t["topic"], t["count"], t["connections"]) for t in topics] == [
        ("/chatter", 1, 1),
        ("/rosout", 10, 3),
    ]
    assert report["summary_sections"] is None
    capsys.readouterr()
    assert main(["inspect", str(bag)]) == 0
    assert "| /rosout | std_msgs/msg/String | ros1 | 10 (3 connections) |" in capsys.readouterr().out


def test_mcap_channels_of_one_topic_are_one_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "two.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start()
        s1 = w.register_schema("pkg/A", "jsonschema", b"{}")
        s2 = w.register_schema("pkg/B", "jsonschema", b"{}")
        for t, sid in enumerate([s1, s2]):
            w.add_message(w.register_channel("/mixed", "json", sid), t, b"{}", t)
        w.finish()
    assert _rows(_inspect(path, capsys)) == {"/mixed": ("pkg/msg/A | pkg/msg/B", 2)}


def test_channels_only_in_the_chunks_are_read_through_the_index(tmp_path: Path) -> None:
    """Without the summary's channels, the chunk index still gives the messages in log-time order."""
    path = tmp_path / "reversed.mcap"
    n = 2000  # further out of order than the window a read from the start mends
    with path.open("wb") as fh:
        w = Writer(fh, chunk_size=4096, repeat_channels=False, repeat_schemas=False)
        w.start()
        cid = w.register_channel("/late", "json", w.register_schema("pkg/T", "jsonschema", b"{}"))
        for i in range(n):
            w.add_message(cid, (n - i) * 1_000, b"{}", 0, sequence=i)
        w.finish()
    with open_recording(path) as rec:
        assert rec.indexed  # type: ignore[attr-defined]
        assert [(t.topic, t.msgtype, t.count) for t in rec.topics.values()] == [("/late", "pkg/msg/T", n)]
        times = [m.log_time for m in rec.messages()]
    assert times == sorted(times) and len(times) == n
    assert rec.time_range == (1_000, n * 1_000)


def test_a_damaged_summary_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path / "a.mcap")
    data = bytearray(path.read_bytes())
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)
    data[summary_start + 12] ^= 0xFF  # inside the summary's first record: its CRC fails
    path.write_bytes(bytes(data))
    report = _inspect(path, capsys)
    assert report["summary_sections"] == ["damaged"]
    assert _rows(report) == {"/things": ("pkg/msg/Thing", 5), "/text": ("", 1)}  # read from the start
    assert report["truncated"]
