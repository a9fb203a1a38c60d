"""Chunks copied whole into annotated.mcap: the same messages as copying them one by one, the input's chunk
records byte for byte, and every file written and read back with the real ``mcap`` libraries."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from recordings import (
    DETECTIONS_TYPE,
    RAW,
    McapTopic,
    detections_cdr,
    flip_bytes,
    raw_image_cdr,
    stamp_of,
    write_mcap,
)

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import open_recording
from agrisort_logs.rosmsgs import make_typestore
from agrisort_logs.write import McapWriter, annotated, outputs

Msg = tuple[str, int, int, int, bytes]


def _read(path: Path) -> list[Msg]:
    """(topic, log time, publish time, sequence, data) in log-time order, CRCs checked, by mcap's reader."""
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
            for _, c, m in reader.iter_messages(log_time_order=True)
        ]


def _streamed(path: Path) -> list[Msg]:
    """The same read from the start, record by record (no index), as a streaming reader does."""
    with path.open("rb") as fh:
        channels: dict[int, str] = {}
        out = []
        for r in StreamReader(fh, validate_crcs=True).records:
            kind = type(r).__name__
            if kind == "Channel":
                channels[r.id] = r.topic
            elif kind == "Message":
                assert r.channel_id in channels, "a message before its channel record"
                out.append((channels[r.channel_id], r.log_time, r.publish_time, r.sequence, bytes(r.data)))
    return sorted(out, key=lambda m: m[1])


def _chunk_bodies(path: Path) -> list[bytes]:
    """The body of every chunk record of a file, as stored."""
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        bodies = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            fh.seek(ci.chunk_start_offset)
            opcode, length = struct.unpack("<BQ", fh.read(9))
            assert opcode == 0x06 and length + 9 == ci.chunk_length
            bodies.append(fh.read(length))
    return bodies


def _recording(
    path: Path, compression: str | None, frames: int = 12, size: tuple[int, int] = (48, 64)
) -> Path:
    store = make_typestore(2)
    rng = np.random.default_rng(7)
    msgs = []
    for k in range(frames):
        stamp = stamp_of(k)
        pixels = rng.integers(0, 255, (*size, 3), dtype=np.uint8)
        msgs.append((0, stamp, raw_image_cdr(store, stamp, pixels, "rgb8")))
        box = np.array([[4.0 + k, 4.0, 20.0 + k, 20.0]])
        msgs.append((1, stamp + 50_000_000, detections_cdr(store, stamp, box, np.array([0.9]))))
    topics = [McapTopic("/camera/image_raw", RAW), McapTopic("/detections", DETECTIONS_TYPE)]
    # small chunks: the first holds the schemas and channels (copied message by message), the rest messages
    return write_mcap(path, topics, msgs, chunk_size=20_000, compression=compression)


def _copy(src: Path, dst: Path, whole: bool, compression: str) -> McapWriter:
    store = make_typestore(2)
    w = McapWriter(dst, compression=compression, whole_chunks=whole)
    with open_recording(src) as rec:
        for info in rec.topics.values():
            w.add_input_topic(info, store)
        for msg in rec.messages():
            w.copy(msg)
    w.commit()
    return w


@pytest.mark.parametrize("compression", [None, "zstd", "lz4"])
def test_whole_chunks_copy_the_same_messages(tmp_path: Path, compression: str | None) -> None:
    src = _recording(tmp_path / "in.mcap", compression)
    comp = compression or ""
    whole = _copy(src, tmp_path / "whole.mcap", True, comp)
    single = _copy(src, tmp_path / "single.mcap", False, comp)
    assert whole.whole_chunks_copied >= 3 and single.whole_chunks_copied == 0
    assert whole.messages == single.messages == len(_read(src))
    assert _read(tmp_path / "whole.mcap") == _read(tmp_path / "single.mcap") == _read(src)
    assert _streamed(tmp_path / "whole.mcap") == _streamed(src)
    # the input's chunks that hold only messages are in the output byte for byte, compressed as they were
    in_bodies = _chunk_bodies(src)
    out_bodies = set(_chunk_bodies(tmp_path / "whole.mcap"))
    assert sum(b in out_bodies for b in in_bodies) == whole.whole_chunks_copied == len(in_bodies) - 1
    with (tmp_path / "whole.mcap").open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == whole.messages
    assert {ci.compression for ci in summary.chunk_indexes} == {comp}


def test_a_damaged_chunk_is_skipped_and_the_others_copied_whole(tmp_path: Path) -> None:
    src = _recording(tmp_path / "in.mcap", None)
    with src.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    third = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[2]
    bad = flip_bytes(src, tmp_path / "bad.mcap", third.chunk_start_offset + third.chunk_length - 40, 4)
    w = _copy(bad, tmp_path / "out.mcap", True, "")
    with open_recording(bad) as rec:
        list(rec.messages())
        assert any("CRC" in d.reason for d in rec.damage)
    got = _read(tmp_path / "out.mcap")
    want = [m for m in _read(src) if not third.message_start_time <= m[1] <= third.message_end_time]
    assert got == want and w.whole_chunks_copied >= 2


def _process(src: Path, out: Path, monkeypatch: pytest.MonkeyPatch, whole: bool) -> dict[str, Any]:
    if not whole:
        real = annotated.McapWriter

        def no_whole(*args: Any, **kw: Any) -> McapWriter:
            kw["whole_chunks"] = False
            return real(*args, **kw)

        monkeypatch.setattr(outputs, "McapWriter", no_whole)
    summary = process_recording(src, out, ProcessOptions())
    monkeypatch.undo()
    return {k: Path(v) for k, v in summary.outputs.items()}


@pytest.mark.parametrize("compression", [None, "zstd"])
def test_process_output_is_the_same_with_whole_chunks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compression: str | None
) -> None:
    src = _recording(tmp_path / "in.mcap", compression, frames=12, size=(120, 160))
    a = _process(src, tmp_path / "whole", monkeypatch, True)
    b = _process(src, tmp_path / "single", monkeypatch, False)
    got, want = _read(a["annotated"]), _read(b["annotated"])
    assert sorted(got) == sorted(want)
    images = [m for m in got if m[0] == "/camera/image_raw"]
    assert len(images) == 12 and images == [m for m in _read(src) if m[0] == "/camera/image_raw"]
    for name in ("tracks", "detections", "motion", "bunches", "yield"):
        assert a[name].read_bytes() == b[name].read_bytes() or _same_table(a[name], b[name]), name


def _same_table(a: Path, b: Path) -> bool:
    import pyarrow.parquet as pq

    return bool(pq.read_table(a).equals(pq.read_table(b)))
