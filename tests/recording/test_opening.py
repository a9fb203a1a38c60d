"""open_recording's view of a bag folder's metadata.yaml, and Recording.chunk_compression.

The bags here are written with rosbags' own ROS 2 and ROS 1 writers and the MCAP files with mcap's Writer,
so that the metadata.yaml read is the real rosbag2 layout and the chunks are what mcap writes.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from recordings import McapTopic, chunk_layout, truncated_copy, write_mcap
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml.error import YAMLError

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording import open_recording

STRING = "std_msgs/msg/String"
TEXTS = ["first", "second", "third"]
STAMPS = [1_700_000_000_000_000_000 + k * 100_000_000 for k in range(len(TEXTS))]
STORAGES = {"mcap": (StoragePlugin.MCAP, ".mcap"), "sqlite3": (StoragePlugin.SQLITE3, ".db3")}


def ros2_bag(folder: Path, storage: str = "mcap", compressed: bool = False) -> list[bytes]:
    """A ROS 2 bag of three std_msgs/String messages on /chatter; returns the messages as serialised."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin, _ = STORAGES[storage]
    writer = Ros2Writer(folder, version=9, storage_plugin=plugin)
    if compressed:
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    datas = [bytes(store.serialize_cdr(store.types[STRING](data=t), STRING)) for t in TEXTS]
    with writer:
        conn = writer.add_connection("/chatter", STRING, typestore=store)
        for stamp, data in zip(STAMPS, datas, strict=True):
            writer.write(conn, stamp, data)
    return datas


def read_datas(path: Path) -> tuple[str, list[bytes]]:
    with open_recording(path) as rec:
        return rec.message_compression, [m.data for m in rec.messages()]


# ----------------------------------------------------------------------------------------------------------
# metadata.yaml
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compressed", [False, True], ids=["plain", "message-zstd"])
@pytest.mark.parametrize("storage", sorted(STORAGES))
def test_metadata_written_by_rosbags_names_the_files_and_the_compression(
    tmp_path: Path, storage: str, compressed: bool
) -> None:
    folder = tmp_path / "bag"
    datas = ros2_bag(folder, storage, compressed)
    meta = (folder / "metadata.yaml").read_text()
    assert "rosbag2_bagfile_information:" in meta and "relative_file_paths:" in meta
    assert ("compression_mode: message" in meta) == compressed
    # a storage file that metadata.yaml does not list sorts first: read, it would fail the bag
    (folder / f"aaa_not_listed{STORAGES[storage][1]}").write_bytes(b"not a storage file\n" * 8)
    compression, read = read_datas(folder)
    assert compression == ("zstd" if compressed else "")
    assert read == datas  # decompressed where the bag compresses each message


def test_metadata_without_compression_keys_reads_uncompressed(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    datas = ros2_bag(folder)
    (name,) = [p.name for p in folder.glob("*.mcap")]
    (folder / "metadata.yaml").write_text(
        f"rosbag2_bagfile_information:\n  version: 4\n  relative_file_paths:\n    - '{name}'\n"
    )
    assert read_datas(folder) == ("", datas)


def test_metadata_listing_no_file_falls_back_to_the_folder(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    datas = ros2_bag(folder)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  relative_file_paths: []\n")
    assert read_datas(folder) == ("", datas)


BROKEN_YAML = {
    "unclosed-flow-list": "rosbag2_bagfile_information:\n  relative_file_paths: [bag_0.mcap\n",
    "bad-indentation": "rosbag2_bagfile_information:\n  relative_file_paths:\n    - a.mcap\n   - b.mcap\n",
    "tab": "rosbag2_bagfile_information:\n\trelative_file_paths: []\n",
    "duplicate-key": "rosbag2_bagfile_information: {}\nrosbag2_bagfile_information: {}\n",
}


@pytest.mark.parametrize("text", BROKEN_YAML.values(), ids=BROKEN_YAML.keys())
def test_metadata_that_is_not_yaml_is_a_recording_error(tmp_path: Path, text: str) -> None:
    folder = tmp_path / "bag"
    ros2_bag(folder)
    meta = folder / "metadata.yaml"
    meta.write_text(text)
    with pytest.raises(RecordingError) as exc:
        open_recording(folder)
    msg = str(exc.value)
    assert str(meta) in msg and "not valid YAML" in msg and "ros2 bag reindex" in msg
    assert "\n" not in msg
    assert isinstance(exc.value.__cause__, YAMLError)
    assert meta.read_text() == text  # only read


NOT_ROSBAG2 = {
    "empty": "",
    "other-mapping": "name: vine-1\nrow: 7\n",
    "a-list": "- bag_0.mcap\n",
    "no-file-list": "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n",
    "file-list-not-a-list": "rosbag2_bagfile_information:\n  relative_file_paths: bag_0.mcap\n",
    "information-not-a-mapping": "rosbag2_bagfile_information: 9\n",
}


@pytest.mark.parametrize("text", NOT_ROSBAG2.values(), ids=NOT_ROSBAG2.keys())
def test_metadata_without_the_rosbag2_keys_is_a_recording_error(tmp_path: Path, text: str) -> None:
    folder = tmp_path / "bag"
    ros2_bag(folder)
    meta = folder / "metadata.yaml"
    meta.write_text(text)
    with pytest.raises(RecordingError) as exc:
        open_recording(folder)
    msg = str(exc.value)
    assert str(meta) in msg and "relative_file_paths" in msg and "ros2 bag reindex" in msg
    assert "\n" not in msg


# ----------------------------------------------------------------------------------------------------------
# chunk_compression
# ----------------------------------------------------------------------------------------------------------


def small_mcap(path: Path, compression: str | None, chunk_size: int = 1 << 20) -> Path:
    """Fifty std_msgs/String messages on /chatter, written with mcap's Writer."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgs = [
        (0, STAMPS[0] + k, bytes(store.serialize_cdr(store.types[STRING](data=f"{k:03d}" * 40), STRING)))
        for k in range(50)
    ]
    return write_mcap(
        path, [McapTopic("/chatter", STRING)], msgs, compression=compression, chunk_size=chunk_size
    )


@pytest.mark.parametrize(("compression", "expected"), [("zstd", "zstd"), ("lz4", "lz4"), (None, "")])
def test_mcap_chunk_compression_is_the_first_chunks(
    tmp_path: Path, compression: str | None, expected: str
) -> None:
    path = small_mcap(tmp_path / "rec.mcap", compression)
    with open_recording(path) as rec:
        assert rec.chunk_compression == expected


def test_mcap_without_chunks_has_no_chunk_compression(tmp_path: Path) -> None:
    path = tmp_path / "unchunked.mcap"
    with path.open("wb") as fh:
        w = McapWriter(fh, use_chunking=False)
        w.start(profile="", library="tests")
        schema = w.register_schema(name="", encoding="", data=b"")
        channel = w.register_channel(topic="/raw", message_encoding="json", schema_id=schema)
        w.add_message(channel_id=channel, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    with open_recording(path) as rec:
        assert rec.chunk_compression is None


def test_mcap_cut_before_its_summary_has_no_chunk_compression(tmp_path: Path) -> None:
    path = small_mcap(tmp_path / "rec.mcap", "zstd", chunk_size=1024)
    _, summary_start = chunk_layout(path)
    cut = truncated_copy(path, tmp_path / "cut.mcap", summary_start)
    with open_recording(cut) as rec:
        assert rec.chunk_compression is None  # read without its index


def test_ros2_mcap_bag_chunk_compression_is_its_files(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    ros2_bag(folder, "mcap")
    (file,) = folder.glob("*.mcap")
    with file.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    with open_recording(folder) as rec:
        assert rec.kind == "ros2-mcap"
        assert rec.chunk_compression == summary.chunk_indexes[0].compression


def test_db3_bag_has_no_chunk_compression(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    ros2_bag(folder, "sqlite3")
    with open_recording(folder) as rec:
        assert rec.kind == "ros2-db3"
        assert rec.chunk_compression is None


def test_ros1_bag_has_no_chunk_compression(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "rec.bag"
    with Ros1Writer(path) as writer:
        conn = writer.add_connection("/chatter", STRING, typestore=store)
        for stamp, text in zip(STAMPS, TEXTS, strict=True):
            writer.write(conn, stamp, store.serialize_ros1(store.types[STRING](data=text), STRING))
    with open_recording(path) as rec:
        assert rec.kind == "ros1"
        assert [m.log_time for m in rec.messages()] == STAMPS
        assert rec.chunk_compression is None
