"""What every recording reader gives: topics, raw messages in log-time order, attachments, metadata."""

from __future__ import annotations

import heapq
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Literal

import zstandard

from agrisort_logs.errors import RecordingError

__all__ = [
    "Attachment",
    "Damage",
    "RawChunk",
    "RawMessage",
    "Recording",
    "RecordingKind",
    "TopicInfo",
    "in_time_order",
    "normalise_type",
    "open_checked",
]

RecordingKind = Literal["mcap", "ros2-mcap", "ros2-db3", "ros1"]
"""What a recording is: an MCAP file, a ROS 2 bag with MCAP or SQLite storage, or a ROS 1 bag."""

REORDER_WINDOW = 512
"""Messages held to put a file read in file order into log-time order."""


def normalise_type(name: str) -> str:
    """Give a message type name the ROS 2 form ``pkg/msg/Type``.

    ``pkg/Type`` (ROS 1, or a ROS 2 schema written without the ``/msg/`` infix) becomes
    ``pkg/msg/Type``; names that already have three parts, or a single part, are kept.
    """
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def in_time_order(messages: Iterable[RawMessage], window: int = REORDER_WINDOW) -> Iterator[RawMessage]:
    """Messages of a file read in file order, put in log-time order through a window of ``window``.

    Recorders write messages nearly in log-time order, so a small window sorts them with bounded memory;
    ties keep their file order.
    """
    heap: list[tuple[int, int, RawMessage]] = []
    for n, msg in enumerate(messages):
        heapq.heappush(heap, (msg.log_time, n, msg))
        if len(heap) > window:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def open_checked(path: Path, magic: bytes, what: str) -> tuple[BinaryIO, int]:
    """Open a file for reading and check that it starts with ``magic``.

    Returns:
        The file, positioned after the magic, and its size in bytes.

    Raises:
        RecordingError: The file cannot be opened, or is not a ``what``.
    """
    try:
        fh: BinaryIO = path.open("rb")
        size = path.stat().st_size
    except OSError as err:
        raise RecordingError(f"{path}: cannot open ({err.strerror}); check the path and permissions") from err
    if fh.read(len(magic)) != magic:
        fh.close()
        raise RecordingError(f"{path}: not {what}; give an .mcap file, a ROS 2 bag folder or a .bag")
    return fh, size


@dataclass(frozen=True)
class TopicInfo:
    """One channel (MCAP) or connection (bag) of a recording.

    Attributes:
        id: The channel or connection id, unique in the recording.
        topic: Topic name.
        msgtype: Message type in the ``pkg/msg/Type`` form.
        schema_name: The type name exactly as the file spells it.
        encoding: Message encoding: ``cdr`` (ROS 2), ``ros1``, ``json``, ``protobuf``...
        schema_encoding: ``ros2msg``, ``ros2idl``, ``ros1msg``, ``protobuf``... or "" when unknown.
        definition: The schema data (message definition text for ROS), possibly empty.
        md5: The ROS 1 md5sum ("" elsewhere).
        count: Messages on the topic, or None when the file does not say.
        metadata: Channel metadata (MCAP) or connection header fields (ROS 1).
        schema_id: The schema id in the input MCAP (0 for none), for a faithful copy.
    """

    id: int
    topic: str
    msgtype: str
    schema_name: str
    encoding: str
    schema_encoding: str = ""
    definition: bytes = b""
    md5: str = ""
    count: int | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    schema_id: int = 0


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as stored: its bytes are never decoded or changed here.

    Attributes:
        topic_id: The :class:`TopicInfo` id it belongs to.
        log_time: Log (receive) time in nanoseconds.
        publish_time: Publish time in nanoseconds (the log time where the format has none).
        sequence: MCAP sequence number (0 where the format has none).
        data: The serialised message.
        chunk: The MCAP chunk it was read from, where that chunk can be copied whole (see
            :class:`RawChunk`); None elsewhere.
    """

    topic_id: int
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    chunk: RawChunk | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True, eq=False)
class RawChunk:
    """An MCAP chunk record as the file holds it, for a writer to copy whole instead of message by message.

    A reader gives one (as :attr:`RawMessage.chunk` of each of its messages) only for a chunk that read
    whole, whose CRC holds and that holds nothing but messages, every one of which it yields as it is, on
    the channel ids of the file (the recording's topic ids).

    Attributes:
        key: Tells the chunk from the recording's other chunks (its offset in the file).
        body: The chunk record's body (everything after its opcode and length), as stored: still compressed.
        start_time: Its messages' first log time.
        end_time: Their last log time.
        compression: ``""``, ``"zstd"`` or ``"lz4"``.
        compressed_size: Bytes of its (compressed) records.
        uncompressed_size: Bytes of its records once decompressed.
        index: Channel id to the (log time, offset in the decompressed records) of its messages, in file
            order: its message index.
        count: How many messages it holds.
    """

    key: int
    body: bytes | memoryview
    start_time: int
    end_time: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    index: dict[int, list[tuple[int, int]]]
    count: int


@dataclass(frozen=True)
class Attachment:
    """An MCAP attachment (a calibration file, a map...)."""

    name: str
    media_type: str
    log_time: int
    create_time: int
    data: bytes


@dataclass(frozen=True)
class Damage:
    """A part of a recording that could not be read.

    Attributes:
        offset: Byte offset in the file where the damage starts (-1 when unknown).
        reason: What was wrong, in words.
        truncated: True when the file ends there (cut off mid-write).
    """

    offset: int
    reason: str
    truncated: bool


class Recording(ABC):
    """An open recording. Use as a context manager; the input file is only ever read.

    Attributes:
        path: The recording as given (file or bag folder).
        kind: ``mcap``, ``ros2-mcap``, ``ros2-db3`` or ``ros1``.
        ros_version: 1 or 2 (what the annotated output will be).
        profile: The MCAP profile ("" for bags).
        damage: What could not be read, filled as reading goes on (and up front where a file has no index).
        message_compression: "zstd" where a ROS 2 bag compresses each message; :meth:`messages` then
            yields them decompressed.
    """

    path: Path
    kind: RecordingKind
    ros_version: int
    profile: str = ""

    def __init__(self) -> None:
        self.damage: list[Damage] = []
        self.message_compression = ""  # "zstd" for ROS 2 bags with compression_mode: message

    @property
    def truncated(self) -> bool:
        """True when the recording was cut off (or damaged) and not every message could be read."""
        return bool(self.damage)

    @property
    def chunk_compression(self) -> str | None:
        """The compression of the recording's MCAP chunks, for an MCAP output to use the same.

        Returns:
            ``"zstd"``, ``"lz4"``... as the first chunk of the (first) file declares it, ``""`` for
            uncompressed chunks, or None when the recording has no MCAP chunk index (a bag of another
            storage, or an MCAP file without chunks or read without its index).
        """
        return None

    @property
    def summary_sections(self) -> list[str] | None:
        """The kinds of record an MCAP summary holds ("schemas", "statistics"...); None for other formats."""
        return None

    @property
    @abstractmethod
    def topics(self) -> dict[int, TopicInfo]:
        """The topics, by id."""

    @property
    @abstractmethod
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in nanoseconds, or None for an empty recording."""

    @abstractmethod
    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in log-time order (ties in file order), streaming with bounded memory.

        Args:
            topic_ids: Only these topics (None: all).
        """

    def _decompress(self, data: bytes) -> bytes:
        """Undo a ROS 2 bag's per-message compression (zstd)."""
        try:
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        except zstandard.ZstdError as err:
            raise RecordingError(
                f"{self.path}: a message does not decompress ({err}); the bag is damaged"
            ) from err

    def attachments(self) -> Iterator[Attachment]:
        """The attachments, one at a time (none for bags)."""
        return iter(())

    def metadata(self) -> Iterator[tuple[str, dict[str, str]]]:
        """The metadata records as (name, key/value map) (none for bags)."""
        return iter(())

    def close(self) -> None:
        """Release the file handles."""
        return None

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
