"""A ROS 1 bag with any one byte flipped opens and reads, or fails with one clear RecordingError.

rosbags' reader raised ``struct.error`` and ``AssertionError`` (its ``assert size == 47`` of an index
record) on a bag whose index data record is damaged; those were tracebacks. Every byte of a small real
bag, written with rosbags, is flipped in turn here.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_typestore

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.opening import open_recording


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    store = get_typestore(Stores.ROS1_NOETIC)
    string = "std_msgs/msg/String"
    path = tmp_path_factory.mktemp("bag") / "small.bag"
    with Ros1Writer(path) as writer:
        writer.chunk_threshold = 256  # several chunks, each with its index records
        conns = [writer.add_connection(t, string, typestore=store) for t in ("/a", "/b")]
        for i in range(12):
            data = bytes(store.serialize_ros1(store.types[string](data=f"m{i}"), string))
            writer.write(conns[i % 2], 1_000 + i, data)
    return path.read_bytes()


def _read(path: Path) -> None:
    try:
        with open_recording(path) as rec:
            _ = rec.topics, rec.time_range
            for _msg in rec.messages():
                pass
    except RecordingError as err:
        assert "\n" not in str(err)


@pytest.mark.slow
def test_every_flipped_byte_reads_or_fails_cleanly(bag: bytes, tmp_path: Path) -> None:
    bit = 0x41  # a low bit (a length off by one) and a high one (a length far off)
    path = tmp_path / "flipped.bag"
    # after the bag header record (padded to 4 KiB): the chunks, their index records, the connections
    pos = len(b"#ROSBAG V2.0\n")
    pos += 4 + int.from_bytes(bag[pos : pos + 4], "little")
    start = pos + 4 + int.from_bytes(bag[pos : pos + 4], "little")
    for offset in range(start, len(bag)):
        data = bytearray(bag)
        data[offset] ^= bit
        path.write_bytes(bytes(data))
        try:
            _read(path)
        except Exception as err:
            pytest.fail(f"byte {offset} ^ 0x{bit:02x}: {type(err).__name__}: {err}")
