"""One MCAP file, read through its summary when intact, scanned from the start when not.

An intact file (valid footer, summary CRC, chunk indexes that point at chunks) is read chunk by chunk through
its index, merging chunks that overlap in time so that messages come in log-time order. Every other file is
read from the start (:class:`~agrisort_logs.recording.mcap.stream.McapStream`): a file cut off mid-write or
with a damaged summary (noted as damage), and an intact one that has no chunk index to read through (an
unchunked file, or one without a summary). A damaged chunk (bad CRC, undecompressable) is skipped and
reported; a chunk cut off by the end of the file gives up the messages it holds whole.
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

from mcap.records import Channel, ChunkIndex, Header, Metadata, Schema, Statistics

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.mcap.index import SECTION_NAMES, Tally, message_index_tally
from agrisort_logs.recording.mcap.records import (
    FOOTER_LEN,
    MAGIC,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    BadRecordError,
    attachment_record,
    chunk_record,
    inner_records,
    message_record,
    parse_record,
    plausible_opcode,
)
from agrisort_logs.recording.mcap.stream import McapStream
from agrisort_logs.recording.model import Attachment, RawChunk, open_checked

__all__ = ["FileMessage", "McapFileReader"]

FileMessage = tuple[int, int, int, int, bytes, RawChunk | None]
"""(log_time, channel_id, sequence, publish_time, data, chunk) of one message of a file."""


class McapFileReader(McapStream):
    """One MCAP file: its summary (when intact) or a first scan of it.

    Raises:
        RecordingError: The file cannot be opened, is not an MCAP file, or its header is damaged.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(path, *open_checked(path, MAGIC, "an MCAP file (bad magic)"))
        self.indexed = False
        self.bad_chunks: set[int] = set()
        try:
            self._read_header()
            try:
                self.indexed = self._read_summary()
            except BadRecordError:
                self.indexed = self.summary_ok = False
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
        if opcode != OP_HEADER or length > self.size - 17:
            raise RecordingError(f"{self.path}: damaged MCAP header record; the file cannot be read")
        body = self.fh.read(length)
        try:
            header = parse_record(Header, body)
            profile_len = struct.unpack_from("<I", body, 0)[0]
            (library_len,) = struct.unpack_from("<I", body, 4 + profile_len)
            if 8 + profile_len + library_len > length:
                raise BadRecordError("header fields run past the header record")
            # bytes after the fields are fields of a later version, to be ignored (the spec's Records);
            # a damaged length instead misplaces the data section: the next record must then make sense
            if 8 + profile_len + library_len < length and not self._record_starts(8 + 9 + length):
                raise BadRecordError("no record where the header record ends")
        except (BadRecordError, struct.error) as err:
            raise RecordingError(f"{self.path}: damaged MCAP header record; the file cannot be read") from err
        self.profile = str(getattr(header, "profile", ""))
        self.data_start = 8 + 9 + length

    def _record_starts(self, offset: int) -> bool:
        """True when a plausible record head (or the end of the file) is at ``offset``."""
        if offset == self.size:
            return True
        self.fh.seek(offset)
        head = self.fh.read(9)
        if len(head) < 9:
            return False
        opcode, length = struct.unpack("<BQ", head)
        return plausible_opcode(opcode) and length <= self.size - offset - 9

    def _read_summary(self) -> bool:
        if self.size < 8 + 9 + FOOTER_LEN + 8:
            return False
        self.fh.seek(self.size - 8)
        if self.fh.read(8) != MAGIC:
            return False
        self.fh.seek(self.size - 8 - FOOTER_LEN)
        foot = self.fh.read(FOOTER_LEN)
        opcode, length, summary_start, _offsets_start, summary_crc = struct.unpack("<BQQQI", foot)
        if opcode != OP_FOOTER or length != 20:
            return False
        self.footer_ok = True
        if summary_start == 0:
            return False
        self.has_summary = True
        footer_at = self.size - 8 - FOOTER_LEN
        if not self.data_start <= summary_start <= footer_at:
            return False
        self.fh.seek(summary_start)
        summary = self.fh.read(footer_at - summary_start)
        if summary_crc != 0 and zlib.crc32(foot[:-4], zlib.crc32(summary)) != summary_crc:
            return False
        stats: Statistics | None = None
        kinds: set[int] = set()
        for opcode, body in inner_records(summary, partial=False):
            data = bytes(body)
            kinds.add(opcode)
            if opcode == OP_SCHEMA:
                schema = parse_record(Schema, data)
                self.schemas[schema.id] = schema
            elif opcode == OP_CHANNEL:
                channel = parse_record(Channel, data)
                self.channels[channel.id] = channel
            elif opcode == OP_CHUNK_INDEX:
                self.chunk_indexes.append(parse_record(ChunkIndex, data))
            elif opcode == OP_STATISTICS:
                stats = parse_record(Statistics, data)
            elif opcode in (OP_ATTACHMENT_INDEX, OP_METADATA_INDEX):
                (offset,) = struct.unpack_from("<Q", data, 0)
                (self.attachment_offsets if opcode == OP_ATTACHMENT_INDEX else self.metadata_offsets).append(
                    offset
                )
        self.summary_sections = [name for op, name in SECTION_NAMES.items() if op in kinds]
        if not self.chunk_indexes:
            # unchunked: an intact summary that gives no index
            self.summary_ok, self.summary_stats = True, stats
            return False
        for ci in self.chunk_indexes:
            if not self.data_start <= ci.chunk_start_offset < summary_start:
                return False
            self.fh.seek(ci.chunk_start_offset)
            head = self.fh.read(9)
            if (
                len(head) < 9
                or head[0] != OP_CHUNK
                or struct.unpack_from("<Q", head, 1)[0] + 9 != ci.chunk_length
            ):
                if summary_crc == 0:
                    return False  # an unverified index that does not fit the file: stream it instead
                # the summary's CRC holds, so the chunk is what is damaged
                self.bad_chunks.add(ci.chunk_start_offset)
        if not self._tally(stats):
            # channels neither in the summary nor in the chunks (in the data section between them)
            self.summary_ok, self.summary_stats = True, stats
            return False
        return True

    def _tally(self, stats: Statistics | None) -> bool:
        """Counts and time range from the message indexes, or the chunks; schemas and channels they hold.

        The Statistics record is used only for the counts of chunks that have no message index, and only
        where the summary names every schema and channel; otherwise those chunks are read.

        Returns:
            False where some counted message's channel is still unknown (or no channel is known at all).
        """
        tally, unindexed = Tally(), []
        for ci in self.chunk_indexes:
            if ci.chunk_start_offset in self.bad_chunks:
                continue
            one = message_index_tally(self.fh, self.size, ci)
            if one is None:
                unindexed.append(ci)
            else:
                tally.merge(one)
        named = set(tally.counts) | (set(stats.channel_message_counts) if stats is not None else set())
        missing = any(cid not in self.channels for cid in named) or any(
            ch.schema_id != 0 and ch.schema_id not in self.schemas for ch in self.channels.values()
        )
        if missing:
            unindexed_at = {ci.chunk_start_offset for ci in unindexed}
            # a schema or channel only inside the chunks: read them all (counting only the unindexed ones)
            for ci in self.chunk_indexes:
                self._scan_chunk(ci, tally if ci.chunk_start_offset in unindexed_at else None)
        elif unindexed and (stats is None or not _stats_fit(stats, self.chunk_indexes)):
            for ci in unindexed:
                self._scan_chunk(ci, tally)
        elif unindexed and stats is not None:
            # no message index, but Statistics that agree with the chunk indexes: its counts and times
            tally = Tally()
            for cid, n in stats.channel_message_counts.items():
                tally.add(cid, n, stats.message_start_time, stats.message_end_time)
        self.counts, self.time_range = tally.counts, tally.time_range
        return bool(self.channels) and all(cid in self.channels for cid in tally.counts)

    def _scan_chunk(self, ci: ChunkIndex, tally: Tally | None) -> None:
        """Take the schemas and channels of one chunk, and (into ``tally``) count its messages."""
        if ci.chunk_start_offset in self.bad_chunks:
            return
        self.fh.seek(ci.chunk_start_offset + 9)
        body = self.fh.read(ci.chunk_length - 9)
        for opcode, rec in self._chunk_records(ci.chunk_start_offset, body, partial=False):
            try:
                if not self._take_definition(opcode, rec) and opcode == OP_MESSAGE and tally is not None:
                    channel_id, _seq, log_time, _pub, _data = message_record(rec)
                    tally.add(channel_id, 1, log_time, log_time)
            except BadRecordError:
                continue  # the message pass notes what it cannot read

    def messages(self, channel_ids: set[int] | None) -> Iterator[FileMessage]:
        """(log_time, channel_id, sequence, publish_time, data, chunk) in log-time order.

        ``chunk`` is the :class:`~agrisort_logs.recording.model.RawChunk` the message came from where that
        chunk can be copied whole (read through the index, whole, nothing but messages that are all
        yielded); None otherwise.
        """
        if self.indexed:
            return self._indexed_messages(channel_ids)
        return ((t, c, s, p, d, None) for t, c, s, p, d in self._streamed_messages(channel_ids))

    def _indexed_messages(self, channel_ids: set[int] | None) -> Iterator[FileMessage]:
        pending = sorted(self.chunk_indexes, key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
        if channel_ids is not None:
            pending = [
                ci
                for ci in pending
                if not ci.message_index_offsets or channel_ids & set(ci.message_index_offsets)
            ]
        heap: list[tuple[int, int, int, int, int, int, bytes, RawChunk | None]] = []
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
                for entry in self._chunk_messages(ci, body, channel_ids):
                    heapq.heappush(heap, entry)
            if heap:
                t, _, _, c, s, p, d, chunk = heapq.heappop(heap)
                yield t, c, s, p, d, chunk

    def _chunk_messages(
        self, ci: ChunkIndex, body: bytes, channel_ids: set[int] | None
    ) -> list[tuple[int, int, int, int, int, int, bytes, RawChunk | None]]:
        """The heap entries of one chunk's messages, each with the chunk where it can be copied whole."""
        entries: list[tuple[int, int, int, int, int, int, bytes, RawChunk | None]] = []
        index: dict[int, list[tuple[int, int]]] = {}
        whole, pos = True, 0
        for k, (opcode, rec) in enumerate(self._chunk_records(ci.chunk_start_offset, body, partial=False)):
            at, pos = pos, pos + 9 + len(rec)
            if opcode != OP_MESSAGE:
                whole = False
                continue
            try:
                channel_id, seq, log_time, pub, data = message_record(rec)
            except BadRecordError:
                whole = False
                continue
            if channel_id not in self.channels or (channel_ids is not None and channel_id not in channel_ids):
                whole = False
                continue
            index.setdefault(channel_id, []).append((log_time, at))
            entries.append((log_time, ci.chunk_start_offset, k, channel_id, seq, pub, data, None))
        if whole and entries:
            chunk = _raw_chunk(ci, body, index, len(entries))
            if chunk is not None:
                entries = [(*e[:7], chunk) for e in entries]
        return entries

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
        """The attachment at ``offset``, or None (noted as damage) when it is damaged."""
        body = self._record_at(offset, OP_ATTACHMENT)
        if body is None:
            return None
        try:
            rec = attachment_record(body)
        except BadRecordError:
            self._note(offset, f"damaged attachment at byte {offset} skipped", False)
            return None
        return Attachment(rec.name, rec.media_type, rec.log_time, rec.create_time, rec.data)

    def read_metadata(self, offset: int) -> tuple[str, dict[str, str]] | None:
        """The metadata record at ``offset`` as (name, map), or None (noted as damage) when damaged."""
        body = self._record_at(offset, OP_METADATA)
        if body is None:
            return None
        try:
            rec = parse_record(Metadata, body)
        except BadRecordError:
            self._note(offset, f"damaged metadata record at byte {offset} skipped", False)
            return None
        return str(rec.name), dict(rec.metadata)


def _raw_chunk(
    ci: ChunkIndex, body: bytes, index: dict[int, list[tuple[int, int]]], count: int
) -> RawChunk | None:
    """The chunk record ``body`` (read whole, its CRC checked) as a :class:`RawChunk`, or None if odd."""
    try:
        head = chunk_record(body, partial=False)
    except BadRecordError:
        return None
    starts = [t for times in index.values() for t, _ in times]
    if head.start != min(starts) or head.end != max(starts):
        return None  # a chunk whose header misstates its times is copied message by message
    return RawChunk(
        key=ci.chunk_start_offset,
        body=body,
        start_time=head.start,
        end_time=head.end,
        compression=head.compression,
        compressed_size=len(head.data),
        uncompressed_size=head.uncompressed_size,
        index=index,
        count=count,
    )


def _stats_fit(stats: Statistics, chunk_indexes: list[ChunkIndex]) -> bool:
    """True when a Statistics record agrees with the chunk indexes.

    Its chunk count, its message count summed per channel, and its time range the chunks' (which the
    same writer took from the messages).
    """
    summed = sum(stats.channel_message_counts.values())
    if stats.chunk_count != len(chunk_indexes) or stats.message_count != summed:
        return False
    if not stats.message_count:
        return True
    first = min(ci.message_start_time for ci in chunk_indexes)
    last = max(ci.message_end_time for ci in chunk_indexes)
    return (stats.message_start_time, stats.message_end_time) == (first, last)
