"""Writing one MCAP file record by record: chunks of messages, chunks copied whole, indexes and a summary.

What :class:`McapFile` writes is what ``mcap``'s own ``Writer`` writes (a header, chunks each followed by
their message indexes, a data end, then a summary of schemas, channels, statistics, chunk, attachment and
metadata indexes and summary offsets, and a footer whose CRC covers the summary), with three differences
that make copying a recording cheap:

* a chunk of the input that nothing changes is written as it was read (:meth:`McapFile.add_chunk`): its
  compressed bytes and its CRC as they are, no message taken apart, compressed again or checksummed again;
* the messages of a chunk of ours are written to the file as they are, not first gathered in an in-memory
  stream and then copied into the chunk record (uncompressed chunks), and checksummed with
  :func:`agrisort_logs.checksum.crc32`;
* schemas and channels are given the ids the caller asks for (an input's channel ids, so that its chunks
  can be copied) and are written in the data section outside the chunks, before any message.

The records that are not on the per-message path are serialised with the ``mcap`` package's own record
classes.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from agrisort_logs.checksum import crc32
from agrisort_logs.recording.model import RawChunk

__all__ = ["McapFile"]

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_TIMES = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_COMPRESSIONS = ("", "zstd", "lz4")


class _ChunkBuilder:
    """The messages of the chunk being built: their records' parts, as they will be written."""

    def __init__(self) -> None:
        self.parts: list[bytes | memoryview] = []
        self.size = 0
        self.count = 0
        self.start = 0
        self.end = 0
        self.index: dict[int, list[tuple[int, int]]] = {}

    def add(self, channel_id: int, log_time: int, publish_time: int, sequence: int, data: bytes) -> None:
        head = _MESSAGE_HEAD.pack(
            Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
        )
        if self.count == 0:
            self.start = self.end = log_time
        else:
            self.start = min(self.start, log_time)
            self.end = max(self.end, log_time)
        self.index.setdefault(channel_id, []).append((log_time, self.size))
        self.parts.append(head)
        self.parts.append(data)
        self.size += len(head) + len(data)
        self.count += 1


class McapFile:
    """An MCAP file being written to ``fh``; call :meth:`finish` to write its summary and footer.

    Args:
        fh: The open file (binary, positioned at its start).
        profile: The header's profile (``ros2``, ``ros1``...).
        library: The header's library string.
        compression: The compression of the chunks it builds: ``""``, ``"zstd"`` or ``"lz4"``.
        chunk_size: A chunk is finished once its records pass this many bytes.

    Raises:
        ValueError: An unknown compression.
    """

    def __init__(
        self, fh: BinaryIO, profile: str, library: str, compression: str = "zstd", chunk_size: int = 1 << 20
    ) -> None:
        if compression not in _COMPRESSIONS:
            raise ValueError(f"unknown MCAP chunk compression {compression!r}")
        self._fh = fh
        self._compression = compression
        self._chunk_size = chunk_size
        self._chunk = _ChunkBuilder()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._messages = 0
        self._times = (0, 0)
        self._attachments = 0
        self._metadata = 0
        self._pos = 0
        self._write(MAGIC)
        self._record(Header(profile=profile, library=library))

    # -- low level ---------------------------------------------------------
    def _write(self, data: bytes | memoryview) -> None:
        self._fh.write(data)
        self._pos += len(data)

    def _record(self, record: Header | Schema | Channel | Attachment | Metadata | DataEnd | Footer) -> int:
        """Write one record (serialised by ``mcap``); returns its length in bytes."""
        builder = RecordBuilder()
        record.write(builder)
        data: bytes = builder.end()  # type: ignore[no-untyped-call]
        self._write(data)
        return len(data)

    def _count(self, channel_id: int, n: int, start: int, end: int) -> None:
        self._counts[channel_id] = self._counts.get(channel_id, 0) + n
        self._times = (
            (start, end) if not self._messages else (min(self._times[0], start), max(self._times[1], end))
        )
        self._messages += n

    # -- definitions -------------------------------------------------------
    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        """Write a schema record with the id given (1 or more)."""
        schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas[schema_id] = schema
        self._record(schema)

    def add_channel(
        self, channel_id: int, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> None:
        """Write a channel record with the id given (0 to 65535), before any of its messages."""
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels[channel_id] = channel
        self._record(channel)

    # -- messages and chunks -----------------------------------------------
    def add_message(
        self, channel_id: int, log_time: int, publish_time: int, sequence: int, data: bytes
    ) -> None:
        """Add a message to the chunk being built (finished once it passes the chunk size)."""
        self._chunk.add(channel_id, log_time, publish_time, sequence, data)
        self._count(channel_id, 1, log_time, log_time)
        if self._chunk.size > self._chunk_size:
            self._finish_chunk()

    def add_chunk(self, chunk: RawChunk) -> None:
        """Write a chunk read from another MCAP file as it is, and its message index."""
        start = self._pos
        self._write(_RECORD_HEAD.pack(Opcode.CHUNK, len(chunk.body)))
        self._write(chunk.body)
        for channel_id, times in chunk.index.items():
            self._count(channel_id, len(times), min(t for t, _ in times), max(t for t, _ in times))
        self._index_chunk(
            start,
            chunk.start_time,
            chunk.end_time,
            chunk.index,
            chunk.compression,
            chunk.compressed_size,
            chunk.uncompressed_size,
        )

    def _finish_chunk(self) -> None:
        b = self._chunk
        if not b.count:
            return
        self._chunk = _ChunkBuilder()
        payload: list[bytes | memoryview]
        if self._compression:
            records = b"".join(b.parts)
            crc = crc32(records)
            packed = (
                zstandard.compress(records) if self._compression == "zstd" else lz4.frame.compress(records)
            )
            payload = [packed]
        else:
            crc = 0
            for part in b.parts:
                crc = crc32(part, crc)
            payload = b.parts
        size = sum(len(p) for p in payload)
        name = self._compression.encode()
        head = b"".join(
            [
                _CHUNK_TIMES.pack(b.start, b.end, b.size, crc),
                struct.pack("<I", len(name)),
                name,
                struct.pack("<Q", size),
            ]
        )
        start = self._pos
        self._write(_RECORD_HEAD.pack(Opcode.CHUNK, len(head) + size) + head)
        for part in payload:
            self._write(part)
        self._index_chunk(start, b.start, b.end, b.index, self._compression, size, b.size)

    def _index_chunk(
        self,
        start: int,
        start_time: int,
        end_time: int,
        index: dict[int, list[tuple[int, int]]],
        compression: str,
        compressed_size: int,
        uncompressed_size: int,
    ) -> None:
        """Write the message indexes of the chunk just written at ``start``, and keep its chunk index."""
        chunk_length = self._pos - start
        offsets: dict[int, int] = {}
        index_start = self._pos
        for channel_id, entries in index.items():
            offsets[channel_id] = self._pos
            flat = [v for entry in entries for v in entry]
            self._write(
                _RECORD_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 8 * len(flat))
                + struct.pack(f"<HI{len(flat)}Q", channel_id, 8 * len(flat), *flat)
            )
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_time,
                message_end_time=end_time,
                chunk_start_offset=start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=self._pos - index_start,
                compression=compression,
                compressed_size=compressed_size,
                uncompressed_size=uncompressed_size,
            )
        )

    # -- attachments and metadata ------------------------------------------
    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        """Write an attachment record (outside the chunks) and keep its index."""
        offset = self._pos
        length = self._record(
            Attachment(
                create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
            )
        )
        self._attachments += 1
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside the chunks) and keep its index."""
        offset = self._pos
        length = self._record(Metadata(name=name, metadata=dict(data)))
        self._metadata += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    # -- the end -----------------------------------------------------------
    def finish(self) -> None:
        """Finish the chunk being built; write the data end, the summary, the footer and the closing magic."""
        self._finish_chunk()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self._pos
        builder = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(
            opcode: int,
            records: list[Schema]
            | list[Channel]
            | list[Statistics]
            | list[ChunkIndex]
            | list[AttachmentIndex]
            | list[MetadataIndex],
        ) -> None:
            begin = builder.count
            for r in records:
                r.write(builder)
            groups.append(
                SummaryOffset(
                    group_opcode=opcode, group_start=summary_start + begin, group_length=builder.count - begin
                )
            )

        stats = Statistics(
            message_count=self._messages,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=self._attachments,
            metadata_count=self._metadata,
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._times[0],
            message_end_time=self._times[1],
            channel_message_counts=dict(self._counts),
        )
        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + builder.count
        for g in groups:
            g.write(builder)
        summary: bytes = builder.end()  # type: ignore[no-untyped-call]
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start)
        self._write(summary)
        self._record(
            Footer(
                summary_start=summary_start,
                summary_offset_start=offsets_start,
                summary_crc=crc32(footer_head, crc32(summary)),
            )
        )
        self._write(MAGIC)
