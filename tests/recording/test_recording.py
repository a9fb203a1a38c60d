"""agrisort_logs.recording.open_recording: real bags from ../shared and recordings written here with the real
writers, read back and compared with mcap's and rosbags' own readers; truncated and damaged copies."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import SHARED
from recordings import (
    DET_TOPIC,
    FRAMES,
    Msg,
    chunk_layout,
    convert,
    db3_rows,
    file_state,
    flip_bytes,
    messages_of,
    multiset,
    render,
    truncated_copy,
)
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import Reader as Ros2Reader

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording import Recording, open_recording

RECORDINGS = SHARED / "recordings"
needs_shared = pytest.mark.skipif(not RECORDINGS.is_dir(), reason="../shared/recordings is absent")

TALKER = {
    "/rosout": ("rcl_interfaces/msg/Log", 10),
    "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", 0),
    "/topic": ("std_msgs/msg/String", 10),
}
# (path under ../shared/recordings, kind, {topic: (msgtype, count)})
SHARED_CASES = {
    "talker_mcap-folder": ("ros2/talker_mcap", "ros2-mcap", TALKER),
    "talker_mcap-file": ("ros2/talker_mcap/talker.mcap", "mcap", TALKER),
    "talker_db3": ("ros2/talker_db3", "ros2-db3", TALKER),
    "service_events": (
        "ros2/service_events",
        "ros2-mcap",
        {
            "/test_topic1": ("test_msgs/msg/Strings", 1),
            "/test_topic2": ("test_msgs/msg/Strings", 1),
            "/test_service1/_service_event": ("test_msgs/srv/BasicTypes_Event", 4),
            "/test_service2/_service_event": ("test_msgs/srv/BasicTypes_Event", 4),
            "/events/write_split": ("rosbag2_interfaces/msg/WriteSplitEvent", 0),
        },
    ),
    "cdr_test": (
        "ros2/cdr_test",
        "ros2-mcap",
        {"/test_topic": ("test_msgs/msg/BasicTypes", 3), "/array_topic": ("test_msgs/msg/Arrays", 4)},
    ),
    "schema_without_msg_infix": (
        "ros2/schema_without_msg_infix.mcap",
        "mcap",
        {"topic1": ("test_msgs/msg/BasicTypes", 5)},
    ),
    "ros_numpy_ros2": (
        "ros2/ros_numpy_ros2",
        "ros2-mcap",
        {"/image": ("sensor_msgs/msg/Image", 1), "/compressedimage": ("sensor_msgs/msg/CompressedImage", 1)},
    ),
    "ros1-ros_numpy_test": (
        "ros1/ros_numpy_test.bag",
        "ros1",
        {
            "/image": ("sensor_msgs/msg/Image", 1),
            "/pointcloud": ("sensor_msgs/msg/PointCloud2", 1),
            "/occupancygrid": ("nav_msgs/msg/OccupancyGrid", 1),
            "/vector3": ("geometry_msgs/msg/Vector3", 1),
            "/point": ("geometry_msgs/msg/Point", 1),
            "/quaternion": ("geometry_msgs/msg/Quaternion", 1),
            "/transform": ("geometry_msgs/msg/Transform", 1),
            "/pose": ("geometry_msgs/msg/Pose", 1),
            "/compressedimage": ("sensor_msgs/msg/CompressedImage", 1),
        },
    ),
    "ros1-duckietown": (
        "ros1/duckietown_compressed_image.bag",
        "ros1",
        {"/gym/observations": ("sensor_msgs/msg/CompressedImage", 1)},
    ),
    "ros1-rosbag2_test_bag": (
        "ros1/rosbag2_test_bag.bag",
        "ros1",
        {
            "rosout": ("rosgraph_msgs/msg/Log", 5),
            "string_topic": ("std_msgs/msg/String", 3),
            "int_topic": ("std_msgs/msg/Int32", 3),
        },
    ),
}


def read_all(rec: Recording, topic_ids: set[int] | None = None) -> list[Msg]:
    return [(rec.topics[m.topic_id].topic, m.log_time, m.data) for m in rec.messages(topic_ids)]


def topic_table(rec: Recording) -> dict[str, tuple[str, int | None]]:
    return {t.topic: (t.msgtype, t.count) for t in rec.topics.values()}


def assert_time_ordered(msgs: list[Msg]) -> None:
    times = [t for _, t, _ in msgs]
    assert times == sorted(times)


# ----------------------------------------------------------------------------------------------------------
# The real bags of ../shared
# ----------------------------------------------------------------------------------------------------------


@needs_shared
@pytest.mark.parametrize("case", list(SHARED_CASES), ids=list(SHARED_CASES))
def test_shared_recording_reads_like_the_reference_reader(case: str) -> None:
    rel, kind, topics = SHARED_CASES[case]
    path = RECORDINGS / rel
    before = file_state(path)
    with open_recording(path) as rec:
        assert rec.kind == kind
        assert rec.ros_version == (1 if kind == "ros1" else 2)
        assert topic_table(rec) == topics
        msgs = read_all(rec)
        assert not rec.truncated and rec.damage == []
        tr = rec.time_range
    reference = db3_rows(path) if kind == "ros2-db3" else messages_of(path)
    assert len(msgs) == sum(c for _, c in topics.values()) == len(reference)
    assert multiset(msgs) == multiset(reference)
    assert_time_ordered(msgs)
    assert tr == (min(t for _, t, _ in msgs), max(t for _, t, _ in msgs))
    assert file_state(path) == before  # read only: bytes and mtimes as they were (db3: no journal written)


@needs_shared
@pytest.mark.parametrize(
    "rel",
    [
        "ros2/service_events/bag_with_topics_and_service_events.mcap",
        "ros2/schema_without_msg_infix.mcap",
        "ros2/talker_mcap/talker.mcap",
    ],
    ids=["service_events", "schema_without_msg_infix", "talker"],
)
def test_shared_mcap_count_matches_rosbags_reader(rel: str) -> None:
    path = RECORDINGS / rel
    with Ros2Reader(path) as r:
        expected = multiset((c.topic, t, bytes(d)) for c, t, d in r.messages())
    with open_recording(path) as rec:
        assert multiset(read_all(rec)) == expected


@needs_shared
def test_service_events_bag_is_refused_by_anyreader_but_read_here() -> None:
    path = RECORDINGS / "ros2/service_events"
    with pytest.raises(AnyReaderError), AnyReader([path]) as r:  # the premise: rosbags' high-level reader
        list(r.messages())
    with open_recording(path) as rec:
        events = [m for m in read_all(rec) if m[0].endswith("/_service_event")]
    assert len(events) == 8


@needs_shared
def test_schema_without_msg_infix_is_normalised() -> None:
    with open_recording(RECORDINGS / "ros2/schema_without_msg_infix.mcap") as rec:
        (info,) = rec.topics.values()
    assert info.schema_name == "test_msgs/BasicTypes"  # as the file spells it
    assert info.msgtype == "test_msgs/msg/BasicTypes"


@needs_shared
@pytest.mark.parametrize(
    ("rel", "topic"),
    [
        ("ros2/talker_mcap", "/topic"),
        ("ros2/talker_db3", "/rosout"),
        ("ros1/rosbag2_test_bag.bag", "int_topic"),
        ("ros2/service_events", "/test_service2/_service_event"),
    ],
    ids=["mcap", "db3", "ros1", "service_events"],
)
def test_shared_topic_filter(rel: str, topic: str) -> None:
    path = RECORDINGS / rel
    with open_recording(path) as rec:
        everything = read_all(rec)
        ids = {t.id for t in rec.topics.values() if t.topic == topic}
        only = read_all(rec, ids)
        none = read_all(rec, set())
    assert only and none == []
    assert only == [m for m in everything if m[0] == topic]


# ----------------------------------------------------------------------------------------------------------
# Recordings written here
# ----------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return render(tmp_path_factory.mktemp("rowseq"))


@pytest.fixture(scope="module")
def chunked(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An indexed, uncompressed MCAP of small chunks (two or three messages each)."""
    info = convert(seq, tmp_path_factory.mktemp("chunked"), "mcap", "jpeg", chunk_size=8000, compression=None)
    return info.path


@pytest.fixture(scope="module")
def chunked_zstd(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    info = convert(seq, tmp_path_factory.mktemp("zstd"), "mcap", "jpeg", chunk_size=8000, compression="zstd")
    return info.path


@pytest.mark.parametrize(
    ("fmt", "image", "compression"),
    [
        ("mcap", "jpeg", "zstd"),
        ("mcap", "rgb8", "lz4"),
        ("mcap", "png", None),
        ("ros2-mcap", "jpeg", None),
        ("ros2-mcap", "rgb8-padded", "zstd"),
        ("ros2-db3", "jpeg", None),
        ("ros2-db3", "mono8", None),
        ("ros1", "jpeg", None),
        ("ros1", "rgb8", "bz2"),
    ],
    ids=lambda v: str(v),
)
@pytest.mark.slow
def test_built_recording_reads_like_the_reference_reader(
    seq: Path, tmp_path: Path, fmt: str, image: str, compression: str | None
) -> None:
    info = convert(seq, tmp_path, fmt, image, compression=compression)
    before = file_state(info.path)
    image_type = "sensor_msgs/msg/CompressedImage" if image in ("jpeg", "png") else "sensor_msgs/msg/Image"
    with open_recording(info.path) as rec:
        assert rec.kind == fmt
        assert topic_table(rec) == {
            info.image_topic: (image_type, FRAMES),
            DET_TOPIC: ("vision_msgs/msg/Detection2DArray", FRAMES),
        }
        msgs = read_all(rec)
        assert not rec.truncated
        img_ids = {t.id for t in rec.topics.values() if t.topic == info.image_topic}
        images = read_all(rec, img_ids)
    assert multiset(msgs) == multiset(messages_of(info.path))
    assert len(msgs) == 2 * FRAMES
    assert_time_ordered(msgs)
    assert images == [m for m in msgs if m[0] == info.image_topic]
    assert file_state(info.path) == before


def test_log_time_order_across_overlapping_chunks(seq: Path, tmp_path: Path) -> None:
    """Detections logged 250 ms (2.5 frames) after their images: file order is not log-time order within
    reach of several chunks; messages still come in log-time order."""
    info = convert(seq, tmp_path, "mcap", "jpeg", chunk_size=4000, detections_latency_ns=250_000_000)
    with open_recording(info.path) as rec:
        msgs = read_all(rec)
    assert_time_ordered(msgs)
    assert multiset(msgs) == multiset(messages_of(info.path))


# ----------------------------------------------------------------------------------------------------------
# Truncated and damaged copies
# ----------------------------------------------------------------------------------------------------------


def _cut_point(chunked: Path, where: str) -> tuple[int, int]:
    """(byte offset to cut at, the number of whole messages before it)."""
    chunks, summary_start = chunk_layout(chunked)
    total = sum(len(c.messages) for c in chunks)
    if where == "before-summary":
        return summary_start, total
    if where == "after-last-chunk":
        last = chunks[-1]
        return last.start + last.length, total
    if where == "footer-magic-missing":
        return chunked.stat().st_size - 8, total
    k = {"mid-chunk-early": 2, "mid-chunk": len(chunks) // 2, "mid-last-chunk": len(chunks) - 1}.get(where)
    if k is not None:
        c = chunks[k]
        cut = c.start + c.length // 2
    else:
        assert where == "chunk-boundary"
        c = chunks[len(chunks) // 2]
        cut = c.start
    before = sum(len(x.messages) for x in chunks if x.start + x.length <= cut)
    partial = sum(1 for end in c.message_ends if end <= cut) if cut > c.start else 0
    return cut, before + partial


CUTS = [
    "mid-chunk-early",
    "mid-chunk",
    "mid-last-chunk",
    "chunk-boundary",
    "after-last-chunk",
    "before-summary",
    "footer-magic-missing",
]


@pytest.mark.parametrize("where", CUTS, ids=CUTS)
def test_truncated_mcap_reads_up_to_the_last_intact_message(
    chunked: Path, tmp_path: Path, where: str
) -> None:
    original = messages_of(chunked)
    cut, expected = _cut_point(chunked, where)
    bad = truncated_copy(chunked, tmp_path / "cut.mcap", cut)
    before = file_state(bad)
    with open_recording(bad) as rec:
        msgs = read_all(rec)
        assert rec.truncated
        assert any(d.truncated for d in rec.damage)
        counts = {t.topic: t.count for t in rec.topics.values()}
    assert msgs == original[: len(msgs)]  # a prefix, in order, bytes intact
    assert len(msgs) == expected
    assert sum(c or 0 for c in counts.values()) == len(msgs)
    assert file_state(bad) == before


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8], ids=["30%", "55%", "80%"])
def test_truncated_compressed_mcap_is_a_prefix(chunked_zstd: Path, tmp_path: Path, fraction: float) -> None:
    original = messages_of(chunked_zstd)
    chunks, _ = chunk_layout(chunked_zstd)
    cut = int(chunked_zstd.stat().st_size * fraction)
    whole = sum(len(c.messages) for c in chunks if c.start + c.length <= cut)
    bad = truncated_copy(chunked_zstd, tmp_path / "cut.mcap", cut)
    with open_recording(bad) as rec:
        msgs = read_all(rec)
        assert rec.truncated
    assert msgs == original[: len(msgs)]
    assert whole <= len(msgs) < len(original)


@pytest.mark.parametrize(
    "size", [0, 4, 8, 12, 20], ids=["empty", "in-magic", "magic-only", "in-header-opcode", "in-header-body"]
)
def test_cut_inside_magic_or_header_is_a_recording_error(chunked: Path, tmp_path: Path, size: int) -> None:
    bad = truncated_copy(chunked, tmp_path / "head.mcap", size)
    with pytest.raises(RecordingError, match=r"head\.mcap"), open_recording(bad) as rec:
        read_all(rec)


@pytest.mark.parametrize("compression", [None, "zstd"], ids=["uncompressed", "zstd"])
def test_damaged_chunk_is_skipped_and_the_others_read(
    seq: Path, tmp_path: Path, compression: str | None
) -> None:
    info = convert(seq, tmp_path / "src", "mcap", "jpeg", chunk_size=8000, compression=compression)
    chunks, _ = chunk_layout(info.path)
    k = len(chunks) // 2
    victim = chunks[k]
    bad = flip_bytes(info.path, tmp_path / "bad.mcap", victim.data_start + 100, 32)
    before = file_state(bad)
    with open_recording(bad) as rec:
        assert getattr(rec, "indexed", True)  # the summary is intact: read through the index
        msgs = read_all(rec)
        assert rec.truncated
        assert any(d.offset == victim.start and not d.truncated for d in rec.damage)
    expected = [m for i, c in enumerate(chunks) if i != k for m in c.messages]
    assert msgs == expected
    assert file_state(bad) == before


def test_damaged_chunk_in_a_cut_file_is_skipped(chunked: Path, tmp_path: Path) -> None:
    """No summary (streamed) and a damaged chunk: the chunk is skipped, later chunks still come."""
    chunks, summary_start = chunk_layout(chunked)
    k = 3
    flipped = flip_bytes(chunked, tmp_path / "flip.mcap", chunks[k].data_start + 50, 16)
    bad = truncated_copy(flipped, tmp_path / "bad.mcap", summary_start)
    with open_recording(bad) as rec:
        msgs = read_all(rec)
        assert rec.truncated
    assert msgs == [m for i, c in enumerate(chunks) if i != k for m in c.messages]


# ----------------------------------------------------------------------------------------------------------
# Not recordings
# ----------------------------------------------------------------------------------------------------------


def _not_a_recording(tmp: Path, case: str) -> Path:
    if case == "text-file":
        p = tmp / "notes.mcap"
        p.write_text("this is not a recording\n" * 10)
    elif case == "missing":
        p = tmp / "nothing-here.mcap"
    elif case == "empty-folder":
        p = tmp / "empty_bag"
        p.mkdir()
    elif case == "folder-of-text":
        p = tmp / "text_bag"
        p.mkdir()
        (p / "readme.txt").write_text("hello")
    elif case == "metadata-lists-missing-file":
        p = tmp / "incomplete_bag"
        p.mkdir()
        (p / "metadata.yaml").write_text(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
            "  relative_file_paths:\n    - incomplete_bag_0.mcap\n"
        )
    elif case == "ros1-magic-only":
        p = tmp / "stub.bag"
        p.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 20)
    elif case == "sqlite-not-a-bag":
        import sqlite3

        p = tmp / "other.db3"
        db = sqlite3.connect(p)
        db.execute("CREATE TABLE t (x)")
        db.commit()
        db.close()
    else:
        raise AssertionError(case)
    return p


NOT_RECORDINGS = [
    "text-file",
    "missing",
    "empty-folder",
    "folder-of-text",
    "metadata-lists-missing-file",
    "sqlite-not-a-bag",
]


@pytest.mark.parametrize("case", NOT_RECORDINGS, ids=NOT_RECORDINGS)
def test_not_a_recording_is_a_recording_error_naming_it(tmp_path: Path, case: str) -> None:
    path = _not_a_recording(tmp_path, case)
    before = file_state(path) if path.exists() else {}
    with pytest.raises(RecordingError) as exc, open_recording(path) as rec:
        read_all(rec)
    assert str(path) in str(exc.value)
    assert "\n" not in str(exc.value)
    if path.exists():
        assert file_state(path) == before


def test_ros1_bag_cut_after_its_magic_reads_nothing_or_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "stub.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 20)
    try:
        with open_recording(path) as rec:
            msgs = read_all(rec)
            assert msgs == [] and rec.topics == {}
            assert rec.truncated  # cut off: said so
    except RecordingError as err:
        assert str(path) in str(err)


def test_message_compressed_db3_bag_is_decompressed_or_refused(seq: Path, tmp_path: Path) -> None:
    info = convert(seq, tmp_path, "ros2-db3", "jpeg", compression="zstd")
    assert "compression_mode: message" in (info.path / "metadata.yaml").read_text()
    try:
        with open_recording(info.path) as rec:
            msgs = read_all(rec)
    except RecordingError as err:
        assert str(info.path) in str(err) and "compress" in str(err)
        return
    assert multiset(msgs) == multiset(messages_of(info.path))  # rosbags decompresses them


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.95], ids=["30%", "60%", "95%"])
def test_truncated_ros1_bag_is_a_prefix(seq: Path, tmp_path: Path, fraction: float) -> None:
    info = convert(seq, tmp_path / "src", "ros1", "jpeg", chunk_size=20_000)
    original = messages_of(info.path)
    bad = truncated_copy(info.path, tmp_path / "cut.bag", int(info.path.stat().st_size * fraction))
    before = file_state(bad)
    with open_recording(bad) as rec:
        msgs = read_all(rec)
        assert rec.truncated and any(d.truncated for d in rec.damage)
    assert 0 < len(msgs) < len(original)
    assert msgs == original[: len(msgs)]
    assert file_state(bad) == before
