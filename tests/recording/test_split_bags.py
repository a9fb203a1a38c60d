"""ROS 2 bags split into several storage files: read as one stream merged by log time.

The splits are written with the real writers (mcap's Writer for ``.mcap``, rosbags' rosbag2 Writer for
``.db3``) and named as rosbag2 names them, ``rec_0`` ... ``rec_10``, so that name order (``rec_10`` before
``rec_2``) differs from the natural one. A crashed recorder leaves no metadata.yaml (rosbag2 writes it on
close); where there is one, a split it lists that is missing is reported as damage.
"""

from __future__ import annotations

import shutil
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest
from recordings import (
    COMPRESSED,
    DET_TOPIC,
    PERIOD_NS,
    SPEC,
    McapTopic,
    Msg,
    camera_messages,
    db3_rows,
    file_state,
    messages_of,
    render,
    write_mcap,
)
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import StoragePlugin

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import open_recording
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, make_typestore

SPLITS = 11
FRAMES = 33
IMAGE_TOPIC = "/camera/image_raw/compressed"
TOPICS = [McapTopic(IMAGE_TOPIC, COMPRESSED), McapTopic(DET_TOPIC, DETECTIONS_TYPE)]
DET_DELAY_NS = 2_000_000
"""A frame's detections are logged 2 ms after the frame (the detector's latency)."""


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return render(tmp_path_factory.mktemp("splitseq"), replace(SPEC, frames=FRAMES))


def _layout(seq: Path, layout: str) -> list[list[tuple[int, int, bytes]]]:
    """The (topic index, log time, data) messages of each split, in the order each split is written.

    ``consecutive``: rosbag2's own splitting by duration, split ``i`` holding frames ``3i .. 3i+2`` (and a
    frame's detections, logged after it, sometimes in the next split); ``interleaved``: frame ``k`` in split
    ``k % 11`` and its detections in split ``(k + 5) % 11``, so that every split spans the whole time range.
    """
    msgs = [(i, t + (DET_DELAY_NS if i == 1 else 0), d) for i, t, d in camera_messages(seq, 0, 1)]
    splits: list[list[tuple[int, int, bytes]]] = [[] for _ in range(SPLITS)]
    if layout == "consecutive":
        t0 = min(t for _, t, _ in msgs)
        for m in msgs:  # a split ends 1 ms after its third frame, before that frame's detections
            splits[min(SPLITS - 1, (m[1] - t0 + PERIOD_NS - DET_DELAY_NS // 2) // (3 * PERIOD_NS))].append(m)
        assert all(len(s) == 6 for s in splits[1:-1]) and len(splits[0]) == 5, [len(s) for s in splits]
    else:
        for n, m in enumerate(msgs):
            k = n // 2
            splits[(k + (5 if m[0] == 1 else 0)) % SPLITS].append(m)
    return splits


def mcap_split_bag(folder: Path, seq: Path, layout: str) -> Path:
    """A split ROS 2 MCAP bag without metadata.yaml: rec_0.mcap ... rec_10.mcap."""
    for i, msgs in enumerate(_layout(seq, layout)):
        write_mcap(folder / f"rec_{i}.mcap", TOPICS, msgs, chunk_size=16_000)
    return folder


def db3_split_bag(folder: Path, seq: Path, layout: str) -> Path:
    """A split ROS 2 SQLite bag without metadata.yaml: rec_0.db3 ... rec_10.db3, each written by rosbags."""
    store = make_typestore(2)
    folder.mkdir(parents=True)
    for i, msgs in enumerate(_layout(seq, layout)):
        part = folder.parent / f"part_{i}"
        writer = Ros2Writer(part, version=9, storage_plugin=StoragePlugin.SQLITE3)
        with writer:
            conns = [writer.add_connection(t.topic, t.msgtype, typestore=store) for t in TOPICS]
            for topic, t, data in msgs:
                writer.write(conns[topic], t, data)
        (db,) = part.glob("*.db3")
        shutil.move(db, folder / f"rec_{i}.db3")
        shutil.rmtree(part)
    return folder


BUILDERS = {"mcap": (mcap_split_bag, ".mcap"), "db3": (db3_split_bag, ".db3")}


def file_messages(path: Path) -> list[Msg]:
    """One storage file's messages, read by mcap's reader (MCAP) or a plain SQL query (SQLite)."""
    return db3_rows(path) if path.suffix == ".db3" else messages_of(path)


def metadata(folder: Path, names: list[str], storage: str) -> None:
    """A rosbag2 metadata.yaml listing ``names`` (the layout rosbag2 writes on close)."""
    files = "".join(f"    - {n}\n" for n in names)
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n"
        f"  storage_identifier: {'sqlite3' if storage == 'db3' else 'mcap'}\n"
        f"  relative_file_paths:\n{files}"
        "  compression_format: ''\n  compression_mode: ''\n"
    )


@pytest.mark.parametrize("layout", ["consecutive", "interleaved"])
@pytest.mark.parametrize("storage", sorted(BUILDERS))
@pytest.mark.slow
def test_split_bag_without_metadata_is_merged_by_log_time(
    seq: Path, tmp_path: Path, storage: str, layout: str
) -> None:
    build, suffix = BUILDERS[storage]
    folder = build(tmp_path / "rec", seq, layout)
    assert not (folder / "metadata.yaml").exists()
    files = sorted(folder.glob(f"*{suffix}"))
    assert [f.name for f in files][:3] == [f"rec_0{suffix}", f"rec_1{suffix}", f"rec_10{suffix}"]
    want = Counter(m for f in files for m in file_messages(f))
    before = file_state(folder)
    with open_recording(folder) as rec:
        topics = {tid: t.topic for tid, t in rec.topics.items()}
        got = [(topics[m.topic_id], m.log_time, m.data) for m in rec.messages()]
        assert not rec.truncated and rec.damage == []
        assert {t.topic: t.count for t in rec.topics.values()} == {IMAGE_TOPIC: FRAMES, DET_TOPIC: FRAMES}
        assert rec.time_range == (min(m[1] for m in want), max(m[1] for m in want))
    times = [t for _, t, _ in got]
    assert times == sorted(times), "messages are not in log-time order"
    assert Counter(got) == want and len(got) == 2 * FRAMES
    assert file_state(folder) == before


@pytest.mark.parametrize("storage", sorted(BUILDERS))
def test_ties_across_splits_come_in_natural_file_order(tmp_path: Path, storage: str) -> None:
    """Messages with the same log time in rec_2 and rec_10: rec_2's first (natural order, not name order)."""
    store = make_typestore(2)
    string = store.types["std_msgs/msg/String"]
    folder = tmp_path / "rec"
    texts = {2: b"from rec_2", 10: b"from rec_10"}
    for i in (2, 10):
        data = bytes(store.serialize_cdr(string(data=texts[i].decode()), "std_msgs/msg/String"))
        msgs = [(0, 1_000, data), (0, 2_000 + i, data)]
        if storage == "mcap":
            write_mcap(folder / f"rec_{i}.mcap", [McapTopic("/s", "std_msgs/msg/String")], msgs)
        else:
            part = tmp_path / f"part_{i}"
            with Ros2Writer(part, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
                conn = writer.add_connection("/s", "std_msgs/msg/String", typestore=store)
                for _, t, d in msgs:
                    writer.write(conn, t, d)
            folder.mkdir(exist_ok=True)
            shutil.move(next(part.glob("*.db3")), folder / f"rec_{i}.db3")
    with open_recording(folder) as rec:
        got = [(m.log_time, m.data[-11:].rstrip(b"\0")) for m in rec.messages()]
    assert [t for t, _ in got] == [1_000, 1_000, 2_002, 2_010]
    assert [texts[2] in d for _, d in got] == [True, False, True, False]


@pytest.mark.parametrize("storage", sorted(BUILDERS))
@pytest.mark.slow
def test_split_listed_in_metadata_but_missing_is_damage(seq: Path, tmp_path: Path, storage: str) -> None:
    build, suffix = BUILDERS[storage]
    folder = build(tmp_path / "rec", seq, "interleaved")
    names = [f"rec_{i}{suffix}" for i in range(SPLITS)]
    metadata(folder, names, storage)
    missing = folder / f"rec_3{suffix}"
    lost = Counter(file_messages(missing))
    want = Counter(m for n in names for m in file_messages(folder / n)) - lost
    missing.unlink()
    with open_recording(folder) as rec:
        assert rec.truncated
        assert any(missing.name in d.reason and "missing" in d.reason for d in rec.damage), rec.damage
        topics = {tid: t.topic for tid, t in rec.topics.items()}
        got = [(topics[m.topic_id], m.log_time, m.data) for m in rec.messages()]
    assert Counter(got) == want  # the other splits are read whole
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)


@pytest.mark.parametrize("layout", ["consecutive", "interleaved"])
@pytest.mark.parametrize("storage", sorted(BUILDERS))
@pytest.mark.slow
def test_process_a_split_bag_pairs_every_frame_with_its_detections(
    seq: Path, tmp_path: Path, storage: str, layout: str
) -> None:
    build, _ = BUILDERS[storage]
    folder = build(tmp_path / "rec", seq, layout)
    summary = process_recording(folder, tmp_path / "out", ProcessOptions(decode_workers=0))
    assert not summary.truncated and summary.damage == []
    assert summary.messages_read == 2 * FRAMES
    (cam,) = summary.cameras
    assert cam.frames_read == FRAMES and cam.frames_decoded == FRAMES
    assert cam.frames_without_detections == 0
    assert cam.detections > 0 and cam.tracks > 0


@pytest.mark.slow
def test_process_a_split_bag_with_a_missing_split_says_truncated(seq: Path, tmp_path: Path) -> None:
    folder = mcap_split_bag(tmp_path / "rec", seq, "consecutive")
    metadata(folder, [f"rec_{i}.mcap" for i in range(SPLITS)], "mcap")
    (folder / "rec_10.mcap").unlink()
    summary = process_recording(folder, tmp_path / "out", ProcessOptions(decode_workers=0))
    assert summary.truncated and any("rec_10.mcap" in d for d in summary.damage)
    (cam,) = summary.cameras
    # rec_10 held frames 30-32 and the detections of frame 29 (logged after its frame, past the split)
    assert cam.frames_read == FRAMES - 3 and cam.frames_without_detections == 1
