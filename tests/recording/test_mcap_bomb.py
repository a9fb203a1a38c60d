"""A decompression bomb: a few kilobytes of MCAP whose zstd chunk declares (and inflates to) 256 MiB.

Before, the declared size was trusted, the chunk inflated at once and all its records listed in memory:
35-50 s, 8 GB, then a MemoryError traceback. Now a chunk may declare at most 256 times its compressed
size (or 64 MiB), is never inflated past what it declares, and its records are checked before any is
listed: the bomb is skipped as damage, in well under a second, and the good chunk beside it is read.
The files are written record by record here (no writer makes a bomb).
"""

from __future__ import annotations

import json
import resource
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import zstandard

from agrisort_logs.recording.opening import open_recording

MAGIC = b"\x89MCAP0\r\n"
BOMB = 256 << 20


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _chunk(records: bytes, compression: str, declared: int | None = None) -> bytes:
    data = zstandard.ZstdCompressor(level=19).compress(records) if compression == "zstd" else records
    size = len(records) if declared is None else declared
    body = struct.pack("<QQQI", 0, 0, size, 0) + _string(compression) + struct.pack("<Q", len(data)) + data
    return _record(0x06, body)


def _message(seq: int) -> bytes:
    return _record(0x05, struct.pack("<HIQQ", 1, seq, 100 + seq, 100 + seq) + b"{}")


def _mcap(path: Path, *chunks: bytes) -> Path:
    channel = _record(0x04, struct.pack("<HH", 1, 0) + _string("/t") + _string("json") + struct.pack("<I", 0))
    good = _chunk(channel + b"".join(_message(i) for i in range(3)), "")
    data = MAGIC + _record(0x01, _string("") + _string("test")) + good + b"".join(chunks)
    data += _record(0x0F, struct.pack("<I", 0)) + _record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC
    path.write_bytes(data)
    return path


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # 3 GiB: the old reader needed 8


@pytest.mark.slow
def test_the_bomb_is_skipped_quickly_in_bounded_memory(tmp_path: Path) -> None:
    zeros = b"\0" * (BOMB - 9)
    path = _mcap(tmp_path / "bomb.mcap", _chunk(_record(0x80, zeros), "zstd"))
    assert path.stat().st_size < 16_000
    out = subprocess.run(
        [sys.executable, "-c", "from agrisort_logs.cli import main; raise SystemExit(main())", "inspect",
         "--json", str(path)],
        capture_output=True, text=True, timeout=60, preexec_fn=_limited, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    report = json.loads(out.stdout)
    assert [(t["topic"], t["count"]) for t in report["topics"]] == [("/t", 3)]
    assert report["truncated"]
    assert any("decompression bomb" in d and "256.0 MiB" in d for d in report["damage"]), report["damage"]


@pytest.mark.slow
def test_a_chunk_is_not_inflated_past_what_it_declares(tmp_path: Path) -> None:
    lie = _chunk(_record(0x80, b"\0" * (200 << 20)), "zstd", declared=1 << 20)
    path = _mcap(tmp_path / "lie.mcap", lie)
    with open_recording(path) as rec:
        assert [m.sequence for m in rec.messages()] == [0, 1, 2]
        assert any("inflates past the 1.0 MiB it declares" in d.reason for d in rec.damage), rec.damage


def test_a_plausible_chunk_of_zeros_is_damage_not_records(tmp_path: Path) -> None:
    """A chunk under the floor that inflates to zeros: records of no kind, skipped whole."""
    zeros = _chunk(b"\0" * (8 << 20), "zstd")
    path = _mcap(tmp_path / "zeros.mcap", zeros)
    with open_recording(path) as rec:
        assert [m.sequence for m in rec.messages()] == [0, 1, 2]
        assert any("has no kind (0)" in d.reason for d in rec.damage), rec.damage
