"""Test-data builders for recordings: small rendered sequences, recordings written with the real writers
(mcap's Writer, rosbags, converters.recording), damaged copies, and the real readers' view of a file.

Shared by tests/test_recording.py, tests/test_process.py and tests/test_inspect_cli.py (and free for other
tests to import). Nothing here uses agrisort_logs' own readers, so that tests compare against an
independent view of the bytes.
"""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
import struct
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.typesys.store import Typestore

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.mot import read_detections
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, encode_detections, make_typestore, message_definition
from converters.recording import DEFAULT_START_NS, RecordingInfo, sequence_to_recording

__all__ = [
    "COLOUR",
    "COMPRESSED",
    "DEPTH",
    "DETECTIONS_TYPE",
    "DET_TOPIC",
    "FPS",
    "FRAMES",
    "LEFT",
    "ODD",
    "PERIOD_NS",
    "RAW",
    "RIGHT",
    "RIGHT_OFFSET_NS",
    "SPEC",
    "ChunkInfo",
    "McapTopic",
    "Msg",
    "bgr_frame",
    "camera_messages",
    "chunk_layout",
    "compressed_image_cdr",
    "convert",
    "copy_recording",
    "db3_rows",
    "depth_recording",
    "detections_cdr",
    "file_state",
    "flip_bytes",
    "frame_jpegs",
    "mcap_file",
    "messages_of",
    "multiset",
    "raw_image_cdr",
    "recording_name",
    "render",
    "sequence_detections",
    "stamp_of",
    "truncated_copy",
    "two_camera_recording",
    "write_mcap",
]

FRAMES = 12
FPS = 10.0
PERIOD_NS = round(1e9 / FPS)
SPEC = DemoSpec(name="Row", frames=FRAMES, fps=FPS, width=320, height=192, bunches=8, seed=11)
"""A small, fast rendered row: 12 frames of 320x192 at 10 frames/s."""
DET_TOPIC = "/camera/detections"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
RAW = "sensor_msgs/msg/Image"

Msg = tuple[str, int, bytes]
"""(topic, log time in ns, serialised bytes): one message as the file stores it."""


def render(root: Path, spec: DemoSpec = SPEC) -> Path:
    """Render the demo row ``spec`` under ``root`` and return the MOT sequence folder."""
    return render_demo(root, spec)


def recording_name(fmt: str) -> str:
    """The output name for a recording of format ``fmt``: a file for mcap/ros1, a folder for ROS 2 bags."""
    return {"mcap": "rec.mcap", "ros1": "rec.bag"}.get(fmt, "rec_bag")


def convert(seq: Path, folder: Path, fmt: str, image: str, **kw: Any) -> RecordingInfo:
    """``converters.recording.sequence_to_recording`` into ``folder/<recording_name(fmt)>``."""
    return sequence_to_recording(seq, folder / recording_name(fmt), fmt=fmt, image=image, **kw)


def frame_jpegs(seq: Path) -> list[bytes]:
    """The JPEG bytes of every frame of a MOT sequence, in order."""
    return [p.read_bytes() for p in sorted((seq / "img1").glob("*.jpg"))]


def sequence_detections(seq: Path, frames: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per 0-based frame: (boxes xyxy (N, 4), scores (N,)) from the sequence's det.txt."""
    dets = read_detections(seq / "det" / "det.txt", frames)
    empty = (np.zeros((0, 4)), np.zeros(0))
    return [(dets[k + 1].boxes, dets[k + 1].scores) if k + 1 in dets else empty for k in range(frames)]


def stamp_of(k: int, start_ns: int = DEFAULT_START_NS, fps: float = FPS) -> int:
    """The header stamp the converter gives frame ``k``."""
    return start_ns + round(k * 1e9 / fps)


# ----------------------------------------------------------------------------------------------------------
# Writing MCAP files message by message with mcap's own writer
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class McapTopic:
    """A channel to write: topic and ROS 2 type name."""

    topic: str
    msgtype: str


def _header(store: Typestore, stamp_ns: int, frame_id: str) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    return store.types["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)


def compressed_image_cdr(
    store: Typestore, stamp_ns: int, data: bytes, fmt: str = "jpeg", frame_id: str = "cam"
) -> bytes:
    """A CDR sensor_msgs/msg/CompressedImage holding ``data`` as it is (garbage allowed)."""
    msg = store.types[COMPRESSED](
        header=_header(store, stamp_ns, frame_id), format=fmt, data=np.frombuffer(data, np.uint8)
    )
    return bytes(store.serialize_cdr(msg, COMPRESSED))


def raw_image_cdr(
    store: Typestore, stamp_ns: int, pixels: np.ndarray, encoding: str, frame_id: str = "cam"
) -> bytes:
    """A CDR sensor_msgs/msg/Image of ``pixels`` (H, W[, C]) with any ``encoding`` string."""
    h, w = pixels.shape[:2]
    row = pixels.reshape(h, -1)
    msg = store.types[RAW](
        header=_header(store, stamp_ns, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=row.shape[1] * pixels.dtype.itemsize,
        data=np.frombuffer(np.ascontiguousarray(row).tobytes(), np.uint8),
    )
    return bytes(store.serialize_cdr(msg, RAW))


def detections_cdr(
    store: Typestore, stamp_ns: int, boxes: np.ndarray, scores: np.ndarray, frame_id: str = "cam"
) -> bytes:
    """A CDR vision_msgs/msg/Detection2DArray (the project's encoder: the released vision_msgs 4.x layout)."""
    return encode_detections(store, 2, stamp_ns, frame_id, boxes, scores)


def write_mcap(
    path: Path,
    topics: Sequence[McapTopic],
    messages: Iterable[tuple[int, int, bytes]],
    *,
    chunk_size: int = 1 << 20,
    compression: str | None = "zstd",
    store: Typestore | None = None,
    **writer_options: Any,
) -> Path:
    """A ROS 2 MCAP (cdr channels, ros2msg schemas) written with mcap's Writer.

    Args:
        path: The file to write.
        topics: The channels, in the order their index is used in ``messages``.
        messages: ``(topic index, log time ns, data)``, written in the order given.
        chunk_size: Chunk size in bytes (small values give many chunks).
        compression: "zstd", "lz4" or None.
        store: Typestore for the schemas (default: the project's ROS 2 store).
        writer_options: More of mcap's ``Writer`` arguments (``use_chunking``, ``enable_crcs``...).
    """
    store = store or make_typestore(2)
    kinds = {None: CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=kinds[compression], **writer_options)
        w.start(profile="ros2", library="tests")
        schemas: dict[str, int] = {}
        chans = []
        for t in topics:
            if t.msgtype not in schemas:
                text, _ = message_definition(store, t.msgtype, 2)
                schemas[t.msgtype] = w.register_schema(name=t.msgtype, encoding="ros2msg", data=text.encode())
            chans.append(
                w.register_channel(topic=t.topic, message_encoding="cdr", schema_id=schemas[t.msgtype])
            )
        seq = Counter[int]()
        for i, log_ns, data in messages:
            w.add_message(
                channel_id=chans[i], log_time=log_ns, data=data, publish_time=log_ns, sequence=seq[i]
            )
            seq[i] += 1
        w.finish()
    return path


def camera_messages(
    seq: Path,
    image_topic_index: int,
    det_topic_index: int | None,
    *,
    jpegs: Sequence[bytes] | None = None,
    store: Typestore | None = None,
    start_ns: int = DEFAULT_START_NS,
) -> list[tuple[int, int, bytes]]:
    """The (topic index, log time, data) messages of one camera built from a MOT sequence: its JPEG bytes
    (or ``jpegs``, where a test replaces some) and, with ``det_topic_index``, its det.txt detections."""
    store = store or make_typestore(2)
    frames = jpegs if jpegs is not None else frame_jpegs(seq)
    dets = sequence_detections(seq, len(frames))
    out = []
    for k, data in enumerate(frames):
        stamp = stamp_of(k, start_ns)
        out.append((image_topic_index, stamp, compressed_image_cdr(store, stamp, data)))
        if det_topic_index is not None:
            out.append((det_topic_index, stamp, detections_cdr(store, stamp, *dets[k])))
    return out


LEFT, RIGHT = "/left/camera/image_raw/compressed", "/right/camera/image_raw/compressed"
RIGHT_OFFSET_NS = 3_000_000
"""The right camera's frames come 3 ms after the left's."""


def two_camera_recording(path: Path, left: Path, right: Path) -> Path:
    """A ROS 2 MCAP from two MOT sequences: one camera on each side of the row (:data:`LEFT` with
    ``/left/detections``, :data:`RIGHT` with ``/right/detections``) and a String topic ``/odom_like``."""
    store = make_typestore(2)
    topics = [
        McapTopic(LEFT, COMPRESSED),
        McapTopic("/left/detections", DETECTIONS_TYPE),
        McapTopic(RIGHT, COMPRESSED),
        McapTopic("/right/detections", DETECTIONS_TYPE),
        McapTopic("/odom_like", "std_msgs/msg/String"),
    ]
    msgs = camera_messages(left, 0, 1, store=store)
    msgs += camera_messages(right, 2, 3, store=store, start_ns=stamp_of(0) + RIGHT_OFFSET_NS)
    string = store.types["std_msgs/msg/String"]
    msgs += [
        (
            4,
            stamp_of(k) + 50_000_000,
            bytes(store.serialize_cdr(string(data=f"tick {k}"), "std_msgs/msg/String")),
        )
        for k in range(len(frame_jpegs(left)))
    ]
    msgs.sort(key=lambda m: m[1])
    return write_mcap(path, topics, msgs, chunk_size=64_000)


DEPTH = "/camera/depth/image_raw"
COLOUR = "/camera/color/image_raw/compressed"
ODD = "/camera/ir/image_raw"


def depth_recording(path: Path, seq: Path) -> Path:
    """A ROS 2 MCAP with a colour camera (:data:`COLOUR`, JPEG, with :data:`DET_TOPIC`), a 16UC1 depth camera
    (:data:`DEPTH`) and a camera with an unknown raw encoding "weird8" (:data:`ODD`), all 1/4 size but the
    colour one."""
    store = make_typestore(2)
    topics = [
        McapTopic(DEPTH, RAW),
        McapTopic(COLOUR, COMPRESSED),
        McapTopic(DET_TOPIC, DETECTIONS_TYPE),
        McapTopic(ODD, RAW),
    ]
    jpegs = frame_jpegs(seq)
    h, w = bgr_frame(jpegs[0]).shape[:2]
    depth = np.full((h // 4, w // 4), 1234, np.uint16)
    odd = np.zeros((h // 4, w // 4, 3), np.uint8)
    msgs = []
    dets = sequence_detections(seq, len(jpegs))
    for k, jpeg in enumerate(jpegs):
        t = stamp_of(k)
        msgs += [
            (0, t, raw_image_cdr(store, t, depth, "16UC1")),
            (1, t, compressed_image_cdr(store, t, jpeg)),
            (2, t, detections_cdr(store, t, *dets[k])),
            (3, t, raw_image_cdr(store, t, odd, "weird8")),
        ]
    return write_mcap(path, topics, msgs)


# ----------------------------------------------------------------------------------------------------------
# Damaging copies
# ----------------------------------------------------------------------------------------------------------


def truncated_copy(src: Path, dst: Path, size: int) -> Path:
    """A copy of ``src`` cut to its first ``size`` bytes."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def flip_bytes(src: Path, dst: Path, offset: int, count: int = 16) -> Path:
    """A copy of ``src`` with ``count`` bytes from ``offset`` inverted."""
    data = bytearray(src.read_bytes())
    for i in range(offset, min(offset + count, len(data))):
        data[i] ^= 0xFF
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(bytes(data))
    return dst


@dataclass(frozen=True)
class ChunkInfo:
    """One chunk of an indexed MCAP: where it is, the messages it holds (topic, log time, data) and, for an
    uncompressed chunk, the file offset where each message record ends (empty for compressed chunks)."""

    start: int
    length: int
    data_start: int
    messages: list[Msg]
    message_ends: list[int]


def chunk_layout(path: Path) -> tuple[list[ChunkInfo], int]:
    """The chunks of an indexed MCAP (file order) and the summary's start offset, read with mcap's readers."""
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes, f"{path} has no chunk index"
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    indexes = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
    chunks = []
    with path.open("rb") as fh:
        records = [
            r
            for r in StreamReader(fh, skip_magic=False, emit_chunks=True).records
            if type(r).__name__ == "Chunk"
        ]
    assert len(records) == len(indexes)
    for ci, chunk in zip(indexes, records, strict=True):
        msgs = [
            (topics[r.channel_id], r.log_time, bytes(r.data))
            for r in breakup_chunk(chunk)
            if type(r).__name__ == "Message"
        ]
        header = 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
        ends: list[int] = []
        if chunk.compression == "":  # record ends in the file: where a cut keeps a message whole
            pos, data = 0, chunk.data
            while pos + 9 <= len(data):
                opcode, length = struct.unpack_from("<BQ", data, pos)
                pos += 9 + length
                if opcode == 0x05:
                    ends.append(ci.chunk_start_offset + header + pos)
        chunks.append(
            ChunkInfo(ci.chunk_start_offset, ci.chunk_length, ci.chunk_start_offset + header, msgs, ends)
        )
    footer_start = path.stat().st_size - 8 - 29
    with path.open("rb") as fh:
        fh.seek(footer_start + 9)
        summary_start = int.from_bytes(fh.read(8), "little")
    return chunks, summary_start


# ----------------------------------------------------------------------------------------------------------
# What the real readers see
# ----------------------------------------------------------------------------------------------------------


def mcap_file(path: Path) -> Path:
    """The .mcap file of a recording (itself, or the one in a ROS 2 bag folder)."""
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        assert len(files) == 1, files
        return files[0]
    return path


def messages_of(path: Path) -> list[Msg]:
    """Every message of a recording in the file's order, read with mcap's reader (MCAP) or rosbags (bags)."""
    if path.suffix == ".bag":
        with Ros1Reader(path) as r:
            return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]
    if (path.is_dir() and not list(path.glob("*.mcap"))) or path.suffix == ".db3":
        with Ros2Reader(path if path.is_dir() else path.parent) as r:
            # rosbags 0.11's sqlite3 storage yields nothing for the default empty connection filter
            return [(c.topic, t, bytes(d)) for c, t, d in r.messages(connections=r.connections)]
    with mcap_file(path).open("rb") as fh:
        return [
            (ch.topic, m.log_time, bytes(m.data))
            for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False)
        ]


def db3_rows(path: Path) -> list[Msg]:
    """Every message of a ROS 2 SQLite bag (folder or .db3) as stored, by a plain SQL join (read-only).

    Used where rosbags' reader cannot serve as the reference: with rosbags 0.11 it yields no message at all
    from rosbag2's own talker_db3 test bag (its connection ids follow metadata.yaml, the query the
    database's topic ids).
    """
    files = sorted(path.glob("*.db3")) if path.is_dir() else [path]
    out: list[Msg] = []
    for f in files:
        db = sqlite3.connect(f"file:{f.resolve()}?mode=ro&immutable=1", uri=True)
        try:
            out += [
                (str(n), int(t), bytes(d))
                for n, t, d in db.execute(
                    "SELECT topics.name, messages.timestamp, messages.data FROM messages "
                    "JOIN topics ON messages.topic_id = topics.id ORDER BY messages.timestamp, messages.id"
                )
            ]
        finally:
            db.close()
    return out


def multiset(msgs: Iterable[Msg]) -> Counter[Msg]:
    """Messages as a multiset."""
    return Counter(msgs)


def file_state(path: Path) -> dict[str, tuple[str, int]]:
    """sha256 and mtime of a file, or of every file under a folder: to show that reading changed nothing."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns) for p in files}


def copy_recording(src: Path, dst: Path) -> Path:
    """A writable copy of a recording (file or bag folder)."""
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    return dst


def bgr_frame(jpeg: bytes) -> np.ndarray:
    """A JPEG decoded to BGR."""
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


# vision_msgs 3.x (ROS 2 Foxy/Galactic): BoundingBox2D.center is a geometry_msgs/Pose2D.
FOXY_VISION_MSGS = {
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nDetection2D[] detections\n",
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/BoundingBox2D": "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
}


OUTPUT_TABLES = ("bunches.parquet", "detections.parquet", "motion.parquet", "tracks.parquet", "yield.parquet")
"""The Parquet files of a processed recording's folder."""

OUTPUT_FILES = (*OUTPUT_TABLES, "foxglove-layout.json", "summary.json")
"""Every file of a processed recording's folder but the annotated recording (annotated.mcap or .bag)."""
