"""Reading MCAP files: indexed when the summary is intact, streamed when it is not.

An intact file (a valid footer, a summary whose CRC matches and chunk indexes that point at chunks) is read
chunk by chunk through its index, merging overlapping chunks so that messages come in log-time order; only
the chunks that overlap in time are in memory at once. A file cut off mid-write, or one whose summary is
damaged, is first scanned from the start (for its channels and counts; no message is kept), then streamed
in file order through a small reordering window. A damaged chunk (bad CRC, undecompressable) is skipped and
reported; a chunk cut off by the end of the file gives up the messages it holds whole.

Records are parsed with the ``mcap`` package's record classes; only the chunk walk is ours, since the
``mcap`` readers stop at the first damaged record and sort a whole unindexed file in memory.
"""

from __future__ import annotations

import heapq
import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, ChunkIndex, Header, Metadata, Schema, Statistics

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.model import (
    Attachment,
    Damage,
    RawMessage,
    Recording,
    TopicInfo,
    in_time_order,
    normalise_type,
    open_checked,
)

__all__ = ["MAGIC", "McapRecording", "is_mcap"]

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_CHUNK_INDEX, _OP_ATTACHMENT, _OP_STATISTICS, _OP_METADATA, _OP_DATA_END = 0x08, 0x09, 0x0B, 0x0C, 0x0F
_OP_ATTACHMENT_INDEX, _OP_METADATA_INDEX = 0x0A, 0x0D
_FOOTER_LEN = 1 + 8 + 20
_MAX_CHUNK = 1 << 32


def is_mcap(path: Path) -> bool:
    """True when the file starts with the MCAP magic."""
    try:
        with path.open("rb") as fh:
            return fh.read(8) == MAGIC
    except OSError:
        return False


def _plausible_opcode(opcode: int) -> bool:
    """True for the MCAP record kinds (0x01-0x0f) and the private ones (0x80-0xff)."""
    return 0x01 <= opcode <= 0x0F or opcode >= 0x80


class _BadRecordError(Exception):
    """A record that cannot be parsed (internal; becomes a :class:`Damage`)."""


_R = TypeVar("_R")


def _parse(cls: type[_R], body: bytes) -> _R:
    stream = ReadDataStream(io.BytesIO(body))
    try:
        record: _R = cls.read(stream)  # type: ignore[attr-defined]
    except Exception as err:  # the record classes raise struct/unicode/EOF errors on damaged bytes
        raise _BadRecordError(f"damaged {cls.__name__} record ({type(err).__name__})") from err
    if stream.count > len(body):
        raise _BadRecordError(f"damaged {cls.__name__} record (fields run past its end)")
    return record


def _message(body: bytes | memoryview) -> tuple[int, int, int, int, bytes]:
    if len(body) < 22:
        raise _BadRecordError("message record shorter than its header")
    channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", body, 0)
    return channel_id, sequence, log_time, publish_time, bytes(body[22:])


def _inner_records(data: bytes | memoryview, partial: bool) -> Iterator[tuple[int, memoryview]]:
    """The records inside a chunk's (decompressed) data; ``partial`` stops quietly at an incomplete one."""
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < 9:
            if partial:
                return
            raise _BadRecordError("chunk data ends inside a record header")
        opcode, length = struct.unpack_from("<BQ", view, pos)
        if length > end - pos - 9:
            if partial:
                return
            raise _BadRecordError("a record runs past the end of its chunk")
        yield opcode, view[pos + 9 : pos + 9 + length]
        pos += 9 + length


@dataclass
class _ChunkHead:
    start: int
    end: int
    uncompressed_size: int
    crc: int
    compression: str
    data: bytes | memoryview


def _chunk(body: bytes, partial: bool) -> _ChunkHead:
    try:
        start, end, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
        pos = 32
        compression = bytes(body[pos : pos + clen]).decode("utf-8")
        pos += clen
        (dlen,) = struct.unpack_from("<Q", body, pos)
        pos += 8
    except (struct.error, UnicodeDecodeError) as err:
        raise _BadRecordError("damaged chunk header") from err
    if not partial and dlen != len(body) - pos:
        raise _BadRecordError("chunk data length does not match the record length")
    return _ChunkHead(start, end, usize, crc, compression, memoryview(body)[pos : pos + dlen])


def _decompress(head: _ChunkHead, partial: bool) -> bytes | memoryview:
    try:
        if head.compression == "":
            data = head.data
        elif head.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompressobj().decompress(head.data)
        elif head.compression == "lz4":
            decomp = lz4.frame.LZ4FrameDecompressor()
            data = decomp.decompress(head.data)
        else:
            raise _BadRecordError(f"unknown chunk compression {head.compression!r}")
    except (zstandard.ZstdError, RuntimeError, ValueError, OSError) as err:
        raise _BadRecordError(f"chunk does not decompress ({head.compression})") from err
    if not partial:
        if len(data) != head.uncompressed_size:
            raise _BadRecordError("chunk decompresses to the wrong size")
        if head.crc != 0 and zlib.crc32(data) != head.crc:
            raise _BadRecordError("chunk CRC mismatch")
    return data


class _File:
    """One MCAP file: its summary (when intact) or a first scan of it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh, self.size = open_checked(path, MAGIC, "an MCAP file (bad magic)")
        self.profile = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.time_range: tuple[int, int] | None = None
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_offsets: list[int] = []
        self.metadata_offsets: list[int] = []
        self.damage: list[Damage] = []
        self.indexed = False
        self.footer_ok = False
        self.has_summary = False
        self.bad_chunks: set[int] = set()
        try:
            self._read_header()
            try:
                self.indexed = self._read_summary()
            except _BadRecordError:
                self.indexed = False
            if not self.indexed:
                self.schemas, self.channels, self.counts = {}, {}, {}
                self.attachment_offsets, self.metadata_offsets = [], []
                self.chunk_indexes, self.bad_chunks = [], set()
                self._prescan()
        except OSError as err:
            self.fh.close()
            raise RecordingError(f"{path}: read error ({err.strerror}); check the disk and the file") from err
        except RecordingError:
            self.fh.close()
            raise

    # -- reading the index -------------------------------------------------
    def _read_header(self) -> None:
        head = self.fh.read(9)
        if len(head) < 9:
            raise RecordingError(
                f"{self.path}: file ends before its MCAP header; the recording is empty or cut off"
            )
        opcode, length = struct.unpack("<BQ", head)
        if opcode != _OP_HEADER or length > self.size - 17:
            raise RecordingError(f"{self.path}: damaged MCAP header record; the file cannot be read")
        body = self.fh.read(length)
        try:
            header = _parse(Header, body)
            # profile and library are the whole record: a damaged length would misplace the data section
            profile_len = struct.unpack_from("<I", body, 0)[0]
            (library_len,) = struct.unpack_from("<I", body, 4 + profile_len)
            if 8 + profile_len + library_len != length:
                raise _BadRecordError("header fields do not fill the header record")
        except (_BadRecordError, struct.error) as err:
            raise RecordingError(f"{self.path}: damaged MCAP header record; the file cannot be read") from err
        self.profile = str(getattr(header, "profile", ""))
        self.data_start = 8 + 9 + length

    def _read_summary(self) -> bool:
        if self.size < 8 + 9 + _FOOTER_LEN + 8:
            return False
        self.fh.seek(self.size - 8)
        if self.fh.read(8) != MAGIC:
            return False
        self.fh.seek(self.size - 8 - _FOOTER_LEN)
        foot = self.fh.read(_FOOTER_LEN)
        opcode, length, summary_start, _offsets_start, summary_crc = struct.unpack("<BQQQI", foot)
        if opcode != _OP_FOOTER or length != 20:
            return False
        self.footer_ok = True
        if summary_start == 0:
            return False
        self.has_summary = True
        footer_at = self.size - 8 - _FOOTER_LEN
        if not self.data_start <= summary_start <= footer_at:
            return False
        self.fh.seek(summary_start)
        summary = self.fh.read(footer_at - summary_start)
        if summary_crc != 0 and zlib.crc32(foot[:-4], zlib.crc32(summary)) != summary_crc:
            return False
        stats: Statistics | None = None
        for opcode, body in _inner_records(summary, partial=False):
            data = bytes(body)
            if opcode == _OP_SCHEMA:
                schema = _parse(Schema, data)
                self.schemas[schema.id] = schema
            elif opcode == _OP_CHANNEL:
                channel = _parse(Channel, data)
                self.channels[channel.id] = channel
            elif opcode == _OP_CHUNK_INDEX:
                self.chunk_indexes.append(_parse(ChunkIndex, data))
            elif opcode == _OP_STATISTICS:
                stats = _parse(Statistics, data)
            elif opcode in (_OP_ATTACHMENT_INDEX, _OP_METADATA_INDEX):
                (offset,) = struct.unpack_from("<Q", data, 0)
                (self.attachment_offsets if opcode == _OP_ATTACHMENT_INDEX else self.metadata_offsets).append(
                    offset
                )
        if not self.chunk_indexes or not self.channels:
            return False  # unchunked or channel-less: stream it
        for ci in self.chunk_indexes:
            if not self.data_start <= ci.chunk_start_offset < summary_start:
                return False
            self.fh.seek(ci.chunk_start_offset)
            head = self.fh.read(9)
            if (
                len(head) < 9
                or head[0] != _OP_CHUNK
                or struct.unpack_from("<Q", head, 1)[0] + 9 != ci.chunk_length
            ):
                if summary_crc == 0:
                    return False  # an unverified index that does not fit the file: stream it instead
                # the summary's CRC holds, so the chunk is what is damaged
                self.bad_chunks.add(ci.chunk_start_offset)
        if stats is not None:
            self.counts = dict(stats.channel_message_counts)
            if stats.message_count:
                self.time_range = (stats.message_start_time, stats.message_end_time)
        if self.time_range is None:
            self.time_range = (
                min(ci.message_start_time for ci in self.chunk_indexes),
                max(ci.message_end_time for ci in self.chunk_indexes),
            )
        return True

    # -- streaming ---------------------------------------------------------
    def _note(self, offset: int, reason: str, truncated: bool) -> None:
        if all(d.offset != offset for d in self.damage):
            self.damage.append(Damage(offset, reason, truncated))

    def _chunk_records(self, offset: int, body: bytes, partial: bool) -> Iterator[tuple[int, memoryview]]:
        """The records of one chunk; a damaged chunk is noted and gives none."""
        try:
            head = _chunk(body, partial)
            data = _decompress(head, partial)
            records = list(_inner_records(data, partial))
        except _BadRecordError as err:
            self._note(offset, f"chunk at byte {offset} skipped: {err}", partial)
            return
        yield from records

    def _walk(self) -> Iterator[tuple[int, int, memoryview]]:
        """(offset, opcode, body) of every record of the data section in file order, chunks opened."""
        fh, pos = self.fh, self.data_start
        fh.seek(pos)
        while True:
            head = fh.read(9)
            if len(head) == 0:
                self._note(pos, f"file ends at byte {pos} without a summary (cut off mid-write)", True)
                return
            if len(head) < 9:
                self._note(pos, f"file ends inside a record header at byte {pos} (cut off mid-write)", True)
                return
            opcode, length = struct.unpack("<BQ", head)
            if not _plausible_opcode(opcode):
                self._note(
                    pos, f"unknown record kind 0x{opcode:02x} at byte {pos}; reading stopped there", True
                )
                return
            remaining = self.size - pos - 9
            if length > remaining or (opcode == _OP_CHUNK and length > _MAX_CHUNK):
                if opcode == _OP_CHUNK and length <= _MAX_CHUNK and not self.footer_ok:
                    # a file cut off mid-write: keep the whole records of its last chunk
                    body = fh.read(remaining)
                    n = 0
                    for inner_op, inner in self._chunk_records(pos, body, partial=True):
                        n += 1
                        yield pos, inner_op, inner
                    self._note(
                        pos,
                        f"file ends inside the chunk at byte {pos}; its {n} whole records were kept",
                        True,
                    )
                else:
                    self._note(
                        pos, f"record at byte {pos} runs past the end of the file (cut off or damaged)", True
                    )
                return
            if opcode in (_OP_DATA_END, _OP_FOOTER):
                if length != (4 if opcode == _OP_DATA_END else 20):
                    self._note(pos, f"damaged record at byte {pos}; reading stopped there", True)
                return
            if opcode in (_OP_ATTACHMENT,):
                fh.seek(length, io.SEEK_CUR)
                after = fh.read(9)
                fh.seek(-len(after), io.SEEK_CUR)
                next_at = pos + 9 + length
                if len(after) == 9 and (
                    not _plausible_opcode(after[0])
                    or struct.unpack_from("<Q", after, 1)[0] > self.size - next_at - 9
                ):
                    # the record does not end where the next one starts: its length is damaged
                    self._note(pos, f"damaged attachment record at byte {pos}; reading stopped there", True)
                    return
                yield pos, opcode, memoryview(b"")
            else:
                data = fh.read(length)
                if opcode == _OP_CHUNK:
                    for inner_op, inner in self._chunk_records(pos, data, partial=False):
                        yield pos, inner_op, inner
                else:
                    yield pos, opcode, memoryview(data)
            pos += 9 + length

    def _prescan(self) -> None:
        if not self.footer_ok:
            self._note(
                self.size, "no footer at the end of the file (cut off mid-write?); read from the start", True
            )
        elif self.has_summary:
            # a summary that fails its CRC or does not fit the file: the file is damaged somewhere
            self._note(
                self.size,
                "the summary section is damaged or does not fit the file; read from the start",
                False,
            )
        first, last = None, None
        orphans = 0
        for offset, opcode, body in self._walk():
            try:
                if opcode == _OP_SCHEMA:
                    schema = _parse(Schema, bytes(body))
                    self.schemas.setdefault(schema.id, schema)
                elif opcode == _OP_CHANNEL:
                    channel = _parse(Channel, bytes(body))
                    self.channels.setdefault(channel.id, channel)
                elif opcode == _OP_MESSAGE:
                    channel_id, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
                    if channel_id in self.channels:
                        self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
                        first = log_time if first is None else min(first, log_time)
                        last = log_time if last is None else max(last, log_time)
                    else:
                        orphans += 1
                elif opcode == _OP_ATTACHMENT:
                    self.attachment_offsets.append(offset)
                elif opcode == _OP_METADATA:
                    self.metadata_offsets.append(offset)
            except (_BadRecordError, struct.error):
                self._note(offset, f"damaged record at byte {offset} skipped", False)
        if orphans:
            self._note(-3, f"{orphans} messages skipped: their channel record is missing or damaged", False)
        if first is not None and last is not None:
            self.time_range = (first, last)

    def messages(self, channel_ids: set[int] | None) -> Iterator[tuple[int, int, int, int, bytes]]:
        """(log_time, channel_id, sequence, publish_time, data) in log-time order."""
        if self.indexed:
            return self._indexed_messages(channel_ids)
        return (
            (m.log_time, m.topic_id, m.sequence, m.publish_time, m.data)
            for m in in_time_order(self._file_order(channel_ids))
        )

    def _file_order(self, channel_ids: set[int] | None) -> Iterator[RawMessage]:
        """The messages as the file holds them (topic_id is the channel id here)."""
        for offset, opcode, body in self._walk():
            if opcode != _OP_MESSAGE:
                continue
            try:
                channel_id, seq, log_time, pub, data = _message(body)
            except _BadRecordError:
                self._note(offset, f"damaged message record at byte {offset} skipped", False)
                continue
            if channel_id not in self.channels or (channel_ids is not None and channel_id not in channel_ids):
                continue
            yield RawMessage(channel_id, log_time, pub, seq, data)

    def _indexed_messages(self, channel_ids: set[int] | None) -> Iterator[tuple[int, int, int, int, bytes]]:
        pending = sorted(self.chunk_indexes, key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
        if channel_ids is not None:
            pending = [
                ci
                for ci in pending
                if not ci.message_index_offsets or channel_ids & set(ci.message_index_offsets)
            ]
        heap: list[tuple[int, int, int, int, int, int, bytes]] = []
        i = 0
        while i < len(pending) or heap:
            while i < len(pending) and (not heap or pending[i].message_start_time <= heap[0][0]):
                ci = pending[i]
                i += 1
                if ci.chunk_start_offset in self.bad_chunks:
                    off = ci.chunk_start_offset
                    self._note(
                        off, f"chunk at byte {off} skipped: its record header does not match the index", False
                    )
                    continue
                self.fh.seek(ci.chunk_start_offset + 9)
                body = self.fh.read(ci.chunk_length - 9)
                for k, (opcode, rec) in enumerate(
                    self._chunk_records(ci.chunk_start_offset, body, partial=False)
                ):
                    if opcode != _OP_MESSAGE:
                        continue
                    try:
                        channel_id, seq, log_time, pub, data = _message(rec)
                    except _BadRecordError:
                        continue
                    if channel_id not in self.channels or (
                        channel_ids is not None and channel_id not in channel_ids
                    ):
                        continue
                    heapq.heappush(heap, (log_time, ci.chunk_start_offset, k, channel_id, seq, pub, data))
            if heap:
                t, _, _, c, s, p, d = heapq.heappop(heap)
                yield t, c, s, p, d

    def _record_at(self, offset: int, opcode: int) -> bytes | None:
        """The body of the record of kind ``opcode`` at ``offset``, or None when none is there whole."""
        if not self.data_start <= offset < self.size - 9:
            self._note(
                offset, f"an index points at byte {offset}, outside the data; that record is skipped", False
            )
            return None
        self.fh.seek(offset)
        head = self.fh.read(9)
        if len(head) < 9 or head[0] != opcode:
            return None
        length = struct.unpack_from("<Q", head, 1)[0]
        if length > self.size - offset - 9:
            return None
        return self.fh.read(length)

    def read_attachment(self, offset: int) -> Attachment | None:
        body = self._record_at(offset, _OP_ATTACHMENT)
        if body is None:
            return None
        try:
            rec = _parse(McapAttachment, body)
            (crc,) = struct.unpack_from("<I", body, len(body) - 4)
            if crc != 0 and zlib.crc32(body[:-4]) != crc:  # the CRC covers the record's fields
                raise _BadRecordError("attachment CRC mismatch")
        except (_BadRecordError, struct.error):
            self._note(offset, f"damaged attachment at byte {offset} skipped", False)
            return None
        return Attachment(rec.name, rec.media_type, rec.log_time, rec.create_time, rec.data)

    def read_metadata(self, offset: int) -> tuple[str, dict[str, str]] | None:
        body = self._record_at(offset, _OP_METADATA)
        if body is None:
            return None
        try:
            rec = _parse(Metadata, body)
        except _BadRecordError:
            self._note(offset, f"damaged metadata record at byte {offset} skipped", False)
            return None
        return str(rec.name), dict(rec.metadata)


class McapRecording(Recording):
    """An MCAP file, or the MCAP files of a ROS 2 bag folder read one after the other.

    Args:
        path: The recording as the user gave it (file or folder).
        files: The MCAP files (default: ``[path]``).
        kind: ``mcap`` or ``ros2-mcap``.

    Raises:
        RecordingError: A file cannot be opened or is not an MCAP file.
    """

    def __init__(self, path: Path, files: list[Path] | None = None, kind: str = "mcap") -> None:
        super().__init__()
        self.path = path
        self.kind = kind
        self._files: list[_File] = []
        try:
            for file in files or [path]:
                self._files.append(_File(file))
        except BaseException:
            self.close()
            raise
        self.profile = self._files[0].profile
        self.ros_version = 1 if self.profile == "ros1" else 2
        self._topics: dict[int, TopicInfo] = {}
        self._local: list[dict[int, int]] = []  # per file: channel id -> topic id
        keys: dict[tuple[str, str, str, bytes], int] = {}
        for f in self._files:
            local: dict[int, int] = {}
            for cid, ch in sorted(f.channels.items()):
                schema = f.schemas.get(ch.schema_id)
                name = schema.name if schema is not None else ""
                sdata = bytes(schema.data) if schema is not None else b""
                key = (ch.topic, ch.message_encoding, name, sdata)
                tid = keys.get(key)
                if tid is None:
                    tid = cid if len(self._files) == 1 else len(keys) + 1
                    keys[key] = tid
                    self._topics[tid] = TopicInfo(
                        id=tid,
                        topic=ch.topic,
                        msgtype=normalise_type(name),
                        schema_name=name,
                        encoding=ch.message_encoding,
                        schema_encoding=schema.encoding if schema is not None else "",
                        definition=sdata,
                        count=0,
                        metadata=dict(ch.metadata),
                        schema_id=ch.schema_id,
                    )
                local[cid] = tid
                old = self._topics[tid]
                self._topics[tid] = _with_count(old, (old.count or 0) + f.counts.get(cid, 0))
            self._local.append(local)
        self.damage = [d for f in self._files for d in f.damage]

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The topics, by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in nanoseconds, or None when there are no messages."""
        ranges = [f.time_range for f in self._files if f.time_range is not None]
        if not ranges:
            return None
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    @property
    def indexed(self) -> bool:
        """True when every file was read through an intact index."""
        return all(f.indexed for f in self._files)

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in log-time order (per file; the files of a split bag follow one another)."""
        try:
            for f, local in zip(self._files, self._local, strict=True):
                wanted = None if topic_ids is None else {c for c, t in local.items() if t in topic_ids}
                for log_time, cid, seq, pub, data in f.messages(wanted):
                    if self.message_compression:
                        data = self._decompress(data)
                    yield RawMessage(local[cid], log_time, pub, seq, data)
        except OSError as err:
            raise RecordingError(
                f"{self.path}: read error ({err.strerror}); check the disk and retry"
            ) from err
        finally:
            self._sync_damage()

    def _sync_damage(self) -> None:
        for d in (d for f in self._files for d in f.damage):
            if d not in self.damage:
                self.damage.append(d)

    def attachments(self) -> Iterator[Attachment]:
        """The attachments, read one at a time."""
        for f in self._files:
            for offset in f.attachment_offsets:
                att = f.read_attachment(offset)
                if att is not None:
                    yield att
        self._sync_damage()

    def metadata(self) -> Iterator[tuple[str, dict[str, str]]]:
        """The metadata records."""
        for f in self._files:
            for offset in f.metadata_offsets:
                md = f.read_metadata(offset)
                if md is not None:
                    yield md
        self._sync_damage()

    def close(self) -> None:
        """Close the files."""
        for f in self._files:
            f.fh.close()


def _with_count(info: TopicInfo, count: int) -> TopicInfo:
    return TopicInfo(
        id=info.id,
        topic=info.topic,
        msgtype=info.msgtype,
        schema_name=info.schema_name,
        encoding=info.encoding,
        schema_encoding=info.schema_encoding,
        definition=info.definition,
        md5=info.md5,
        count=count,
        metadata=info.metadata,
        schema_id=info.schema_id,
    )
