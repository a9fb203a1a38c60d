"""Unchunked MCAP files (mcap's ``Writer(use_chunking=False)``): intact ones read as intact, with every
message in log-time order, in every configuration of summary, statistics and CRCs; damaged ones still
read as damaged.

The files are written with mcap's own Writer and checked with mcap's own ``StreamReader``
(``validate_crcs=True``), which is the reference for what the file holds.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any

import pytest
from mcap.stream_reader import StreamReader
from mcap.writer import IndexType, Writer
from recordings import DET_TOPIC, FRAMES, McapTopic, camera_messages, render, write_mcap

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import Damage, open_recording
from agrisort_logs.rosmsgs import DETECTIONS_TYPE

STRING_DEF = b"string data"
IMAGE_TOPIC = "/camera/image_raw/compressed"
Ref = tuple[str, int, bytes]


def unchunked(path: Path, *, order: str = "interleaved", n: int = 600, **options: Any) -> Path:
    """An unchunked MCAP of ``n`` messages on each of /a and /b, one attachment and one metadata record.

    ``order``: "interleaved" (log-time order), "jittered" (a little out of order) or "blocks" (all of /a,
    then all of /b: further out of order than any small window can mend).
    """
    with path.open("wb") as fh:
        w = Writer(fh, use_chunking=False, **options)
        w.start(profile="ros2", library="tests")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", STRING_DEF)
        chans = [w.register_channel(t, "cdr", sid) for t in ("/a", "/b")]
        msgs = [(c, 1_000 + 10 * k + c, bytes([c, k % 256]) * 7) for k in range(n) for c in (0, 1)]
        if order == "jittered":
            msgs = [msgs[i ^ 1] for i in range(len(msgs))]  # neighbours swapped
        elif order == "blocks":
            msgs.sort(key=lambda m: m[0])
        for seq, (c, t, data) in enumerate(msgs):
            w.add_message(chans[c], log_time=t, data=data, publish_time=t, sequence=seq)
        w.add_attachment(5, 6, "calib.yaml", "application/x-yaml", b"k: [1, 2]\n")
        w.add_metadata("robot", {"name": "vine-1"})
        w.finish()
    return path


def reference(path: Path) -> tuple[list[Ref], list[tuple[str, bytes]], list[tuple[str, dict[str, str]]]]:
    """(messages in file order, attachments, metadata) as mcap's StreamReader reads them, CRCs checked."""
    channels: dict[int, str] = {}
    msgs: list[Ref] = []
    atts: list[tuple[str, bytes]] = []
    meta: list[tuple[str, dict[str, str]]] = []
    with path.open("rb") as fh:
        for r in StreamReader(fh, validate_crcs=True).records:
            kind = type(r).__name__
            if kind == "Channel":
                channels[r.id] = r.topic
            elif kind == "Message":
                msgs.append((channels[r.channel_id], r.log_time, bytes(r.data)))
            elif kind == "Attachment":
                atts.append((r.name, bytes(r.data)))
            elif kind == "Metadata":
                meta.append((r.name, dict(r.metadata)))
    return msgs, atts, meta


@dataclass
class Read:
    """What open_recording gives for a file."""

    messages: list[Ref]
    truncated: bool
    damage: list[Damage]
    counts: dict[str, int | None]
    time_range: tuple[int, int] | None
    attachments: list[tuple[str, bytes]]
    metadata: list[tuple[str, dict[str, str]]]
    chunk_compression: str | None


def read(path: Path) -> Read:
    with open_recording(path) as rec:
        topics = {tid: t.topic for tid, t in rec.topics.items()}
        msgs = [(topics[m.topic_id], m.log_time, m.data) for m in rec.messages()]
        atts = [(a.name, a.data) for a in rec.attachments()]
        meta = list(rec.metadata())
        counts = {t.topic: t.count for t in rec.topics.values()}
        return Read(
            msgs, rec.truncated, rec.damage, counts, rec.time_range, atts, meta, rec.chunk_compression
        )


SUMMARY = {
    "full": {},
    "no-statistics": {"use_statistics": False},
    "no-summary-offsets": {"use_summary_offsets": False},
    "no-repeated-records": {"repeat_channels": False, "repeat_schemas": False},
    "statistics-only": {"repeat_channels": False, "repeat_schemas": False, "index_types": IndexType.NONE},
    "no-summary": {
        "repeat_channels": False,
        "repeat_schemas": False,
        "use_statistics": False,
        "index_types": IndexType.NONE,
    },
}
CRCS = {"crcs": {}, "no-crcs": {"enable_crcs": False}, "data-crc": {"enable_data_crcs": True}}


@pytest.mark.parametrize(("summary", "crcs"), list(product(SUMMARY, CRCS)))
@pytest.mark.parametrize("order", ["interleaved", "jittered", "blocks"])
def test_intact_unchunked_mcap_reads_intact_in_log_time_order(
    tmp_path: Path, summary: str, crcs: str, order: str
) -> None:
    path = unchunked(tmp_path / "u.mcap", order=order, **SUMMARY[summary], **CRCS[crcs])
    ref, ref_atts, ref_meta = reference(path)
    got = read(path)
    assert got.damage == [] and not got.truncated
    # every message, in log-time order with ties in file order (a stable sort of the file order)
    assert got.messages == sorted(ref, key=lambda m: m[1])
    assert got.counts == {"/a": 600, "/b": 600}
    assert got.time_range == (min(m[1] for m in ref), max(m[1] for m in ref))
    assert got.attachments == ref_atts and got.metadata == ref_meta
    assert got.chunk_compression is None


def test_topic_filter_on_an_unchunked_mcap_out_of_order(tmp_path: Path) -> None:
    path = unchunked(tmp_path / "u.mcap", order="blocks")
    ref, _, _ = reference(path)
    with open_recording(path) as rec:
        (b,) = [tid for tid, t in rec.topics.items() if t.topic == "/b"]
        got = [("/b", m.log_time, m.data) for m in rec.messages({b})]
        assert not rec.truncated
    assert got == sorted((m for m in ref if m[0] == "/b"), key=lambda m: m[1])


def test_empty_unchunked_mcap_is_intact(tmp_path: Path) -> None:
    path = unchunked(tmp_path / "u.mcap", n=0)
    got = read(path)
    assert got.messages == [] and not got.truncated and got.time_range is None


# -- damage is still seen ----------------------------------------------------------------------------------
def _summary_start(data: bytes) -> int:
    return int(struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0])


def test_unchunked_mcap_with_a_flipped_summary_byte_is_damaged(tmp_path: Path) -> None:
    path = unchunked(tmp_path / "u.mcap")
    data = bytearray(path.read_bytes())
    data[_summary_start(bytes(data)) + 12] ^= 0x55  # inside the summary, which the footer's CRC covers
    path.write_bytes(bytes(data))
    got = read(path)
    assert got.truncated and "summary" in got.damage[0].reason
    assert len(got.messages) == 1200  # the data section itself is intact


def test_unchunked_mcap_missing_a_message_that_its_statistics_count_is_damaged(tmp_path: Path) -> None:
    """A message record cut out of a CRC-less file (footer offsets moved to match): only the summary's
    statistics can tell that a message is missing."""
    path = unchunked(tmp_path / "u.mcap", enable_crcs=False)
    ref, _, _ = reference(path)
    data = path.read_bytes()
    summary_start = _summary_start(data)
    # the first message record: a Message opcode (0x05) after the header, schema and channel records
    pos = 8
    while data[pos] != 0x05:
        pos += 9 + int(struct.unpack_from("<Q", data, pos + 1)[0])
    length = 9 + int(struct.unpack_from("<Q", data, pos + 1)[0])
    cut = bytearray(data[:pos] + data[pos + length :])
    foot = len(cut) - 8 - 29
    _op, _len, start, offsets, crc = struct.unpack_from("<BQQQI", cut, foot)
    assert start == summary_start and crc == 0
    struct.pack_into("<QQ", cut, foot + 9, start - length, offsets - length if offsets else 0)
    path.write_bytes(bytes(cut))
    assert len(reference(path)[0]) == len(ref) - 1  # mcap's reader sees a valid file, one message short
    got = read(path)
    assert len(got.messages) == len(ref) - 1
    assert got.truncated and any("statistics" in d.reason for d in got.damage), got.damage


# -- end to end ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("crcs", ["crcs", "no-crcs"])
@pytest.mark.slow
def test_process_an_unchunked_mcap_is_not_truncated(tmp_path: Path, crcs: str) -> None:
    seq = render(tmp_path / "seq")
    topics = [
        McapTopic(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage"),
        McapTopic(DET_TOPIC, DETECTIONS_TYPE),
    ]
    path = write_mcap(
        tmp_path / "in" / "u.mcap", topics, camera_messages(seq, 0, 1), use_chunking=False, **CRCS[crcs]
    )
    summary = process_recording(path, tmp_path / "out", ProcessOptions(decode_workers=0))
    assert not summary.truncated and summary.damage == []
    assert summary.messages_read == 2 * FRAMES
    (cam,) = summary.cameras
    assert cam.frames_decoded == FRAMES and cam.frames_without_detections == 0
