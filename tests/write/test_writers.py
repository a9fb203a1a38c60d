"""The one writer stack (process's annotated output and the converters): written in tmp_path, read back
with the real readers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag2 import Reader as Ros2Reader

from agrisort_logs.rosmsgs import DETECTIONS_TYPE, decode_detections, encode_detections, make_typestore
from agrisort_logs.write import BagWriter, McapWriter, RecordingWriter, Rosbag2Writer


def _payload(store_version: int, k: int) -> bytes:
    store = make_typestore(store_version)
    box = np.array([[k, 0.0, k + 10.0, 10.0]])
    return encode_detections(store, store_version, 1_000 + k, "cam", box, np.array([0.5]), ids=[str(k)])


def _writer(kind: str, path: Path) -> RecordingWriter:
    if kind == "mcap":
        return McapWriter(path, compression="")
    if kind == "ros1":
        return BagWriter(path, callerid=None)
    return Rosbag2Writer(path, storage="mcap" if kind == "ros2-mcap" else "sqlite3", compression="zstd")


def _read(kind: str, path: Path) -> list[tuple[str, int, bytes, int]]:
    """(topic, log time, data, sequence) of every message."""
    if kind == "mcap":
        with path.open("rb") as fh:
            return [(c.topic, m.log_time, m.data, m.sequence) for _, c, m in make_reader(fh).iter_messages()]
    reader_cls = Ros1Reader if kind == "ros1" else Ros2Reader
    with reader_cls(path) as reader:
        return [(c.topic, t, bytes(raw), 0) for c, t, raw in reader.messages()]


KINDS = [pytest.param(k, id=k) for k in ("mcap", "ros1", "ros2-mcap", "ros2-db3")]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.slow
def test_round_trip(tmp_path: Path, kind: str) -> None:
    version = 1 if kind == "ros1" else 2
    store = make_typestore(version)
    path = tmp_path / ("rec.bag" if kind == "ros1" else "rec.mcap" if kind == "mcap" else "bag")
    w = _writer(kind, path)
    ch = w.add_output_topic("/cam/agrisort/tracks", DETECTIONS_TYPE, store)
    for k in range(3):
        w.write(ch, 1_000 + k, _payload(version, k), sequence=k)
    assert not path.exists()  # nothing under the final name before commit
    w.commit()
    msgs = _read(kind, path)
    assert [(t, lt) for t, lt, _, _ in msgs] == [("/cam/agrisort/tracks", 1_000 + k) for k in range(3)]
    assert [d for _, _, d, _ in msgs] == [_payload(version, k) for k in range(3)]
    if kind == "mcap":
        assert [s for _, _, _, s in msgs] == [0, 1, 2]
    decoded = store.deserialize_ros1 if version == 1 else store.deserialize_cdr
    assert decode_detections(decoded(msgs[2][2], DETECTIONS_TYPE)).boxes[0, 0] == 2.0
    assert w.messages == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left


@pytest.mark.parametrize("kind", KINDS)
def test_abort_leaves_nothing(tmp_path: Path, kind: str) -> None:
    version = 1 if kind == "ros1" else 2
    path = tmp_path / "out"
    w = _writer(kind, path)
    w.write(w.add_output_topic("/t", DETECTIONS_TYPE, make_typestore(version)), 5, _payload(version, 1))
    w.abort()
    assert list(tmp_path.iterdir()) == []


def test_rosbag2_replaces_an_existing_bag(tmp_path: Path) -> None:
    store = make_typestore(2)
    path = tmp_path / "bag"
    for n in (3, 1):
        w = Rosbag2Writer(path)
        ch = w.add_output_topic("/t", DETECTIONS_TYPE, store)
        for k in range(n):
            w.write(ch, 10 + k, _payload(2, k))
        w.commit()
    assert len(_read("ros2-mcap", path)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_bag_writer_callerid(tmp_path: Path) -> None:
    store = make_typestore(1)
    for callerid, want in (("/agrisort_logs", "/agrisort_logs"), (None, None)):
        path = tmp_path / f"{want}.bag"
        w = BagWriter(path, callerid=callerid)
        w.write(w.add_output_topic("/t", DETECTIONS_TYPE, store), 5, _payload(1, 0))
        w.commit()
        with Ros1Reader(path) as reader:
            (conn,) = reader.connections
            assert conn.ext.callerid == want
