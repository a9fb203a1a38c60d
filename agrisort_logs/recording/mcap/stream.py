"""Reading one MCAP file from the start, record by record: for files without a usable chunk index.

A file cut off mid-write, one whose summary is damaged, and an intact file that has no chunk index
(written unchunked, or without a summary) are read this way: a first scan finds the channels, the counts
and the time range (no message kept), then the messages are streamed in file order through a small
reordering window. Where the scan finds the messages of an unchunked file further out of order than the
window mends, they are read in log-time order through their offsets instead.
"""

from __future__ import annotations

import heapq
import io
import struct
from array import array
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from agrisort_logs.recording.mcap.records import (
    MAX_CHUNK,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    BadRecordError,
    chunk_record,
    decompress_chunk,
    inner_records,
    message_record,
    parse_record,
    plausible_opcode,
    records_end,
)
from agrisort_logs.recording.model import REORDER_WINDOW, Damage, RawMessage, in_time_order

__all__ = ["McapStream"]


class _OrderCheck:
    """Whether log times come out sorted from :func:`in_time_order`'s window: its heap, on the times only."""

    def __init__(self) -> None:
        self.heap: list[int] = []
        self.last = -1
        self.sorted = True

    def add(self, log_time: int) -> None:
        heapq.heappush(self.heap, log_time)
        if len(self.heap) > REORDER_WINDOW:
            t = heapq.heappop(self.heap)
            self.sorted = self.sorted and t >= self.last
            self.last = t

    def done(self) -> bool:
        """True when every time added came out in order (what is left in the heap comes out sorted)."""
        return self.sorted and (not self.heap or min(self.heap) >= self.last)


class McapStream:
    """The record-by-record side of one MCAP file (the base of the file reader).

    Attributes:
        path: The file.
        fh: The open file.
        size: Its size in bytes.
        data_start: Where the data section starts (after the header record).
        footer_ok: The file ends with a footer record and the magic.
        has_summary: The footer points at a summary section.
        summary_ok: That summary reads whole (its CRC holds, where it has one), though it has no chunk index.
        summary_stats: Its statistics record, when it has one.
        summary_sections: The kinds of record the summary holds ("schemas", "statistics"...), as
            :data:`~agrisort_logs.recording.mcap.index.SECTION_NAMES` names them; empty without one,
            ``["damaged"]`` where it cannot be used.
        damage: What could not be read.
    """

    def __init__(self, path: Path, fh: BinaryIO, size: int) -> None:
        self.path, self.fh, self.size = path, fh, size
        self.data_start = 0
        self.profile = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.time_range: tuple[int, int] | None = None
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_offsets: list[int] = []
        self.metadata_offsets: list[int] = []
        self.damage: list[Damage] = []
        self.footer_ok = False
        self.has_summary = False
        self.summary_ok = False
        self.summary_stats: Statistics | None = None
        self.summary_sections: list[str] = []
        self._chunked = False  # the scan met a chunk
        self._scattered = False  # the messages are further out of order than the window mends

    def _take_definition(self, opcode: int, body: bytes | memoryview) -> bool:
        """Keep a Schema or Channel record (the first of an id); False for other kinds.

        Raises:
            BadRecordError: The record is damaged.
        """
        if opcode == OP_SCHEMA:
            schema = parse_record(Schema, bytes(body))
            self.schemas.setdefault(schema.id, schema)
        elif opcode == OP_CHANNEL:
            channel = parse_record(Channel, bytes(body))
            self.channels.setdefault(channel.id, channel)
        else:
            return False
        return True

    def _note(self, offset: int, reason: str, truncated: bool) -> None:
        if all(d.offset != offset for d in self.damage):
            self.damage.append(Damage(offset, reason, truncated))

    def _chunk_records(self, offset: int, body: bytes, partial: bool) -> Iterator[tuple[int, memoryview]]:
        """The records of one chunk; a damaged chunk is noted and gives none."""
        try:
            head = chunk_record(body, partial)
            data = decompress_chunk(head, partial)
            end = records_end(data, partial)  # all or none of a chunk: checked first, listed never
        except BadRecordError as err:
            self._note(offset, f"chunk at byte {offset} skipped: {err}", partial)
            return
        yield from inner_records(memoryview(data)[:end], partial=False)

    def _walk(self) -> Iterator[tuple[int, int, memoryview]]:
        """(offset, opcode, body) of every record of the data section in file order, chunks opened.

        The offset is the record's own, or for the records inside a chunk the chunk's.
        """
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
            if not plausible_opcode(opcode):
                self._note(
                    pos, f"unknown record kind 0x{opcode:02x} at byte {pos}; reading stopped there", True
                )
                return
            remaining = self.size - pos - 9
            if length > remaining or (opcode == OP_CHUNK and length > MAX_CHUNK):
                if opcode == OP_CHUNK and length <= MAX_CHUNK and not self.footer_ok:
                    # a file cut off mid-write: keep the whole records of its last chunk
                    self._chunked = True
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
            if opcode in (OP_DATA_END, OP_FOOTER):
                if length < (4 if opcode == OP_DATA_END else 20):  # longer: fields of a later version
                    self._note(pos, f"damaged record at byte {pos}; reading stopped there", True)
                return
            if opcode in (OP_ATTACHMENT,):
                fh.seek(length, io.SEEK_CUR)
                after = fh.read(9)
                fh.seek(-len(after), io.SEEK_CUR)
                next_at = pos + 9 + length
                if len(after) == 9 and (
                    not plausible_opcode(after[0])
                    or struct.unpack_from("<Q", after, 1)[0] > self.size - next_at - 9
                ):
                    # the record does not end where the next one starts: its length is damaged
                    self._note(pos, f"damaged attachment record at byte {pos}; reading stopped there", True)
                    return
                yield pos, opcode, memoryview(b"")
            else:
                data = fh.read(length)
                if opcode == OP_CHUNK:
                    self._chunked = True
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
        elif self.has_summary and not self.summary_ok:
            # a summary that fails its CRC or does not fit the file: the file is damaged somewhere
            self.summary_sections = ["damaged"]
            self._note(
                self.size,
                "the summary section is damaged or does not fit the file; read from the start",
                False,
            )
        first, last = None, None
        orphans = 0
        order = _OrderCheck()
        for offset, opcode, body in self._walk():
            try:
                if self._take_definition(opcode, body):
                    continue
                if opcode == OP_MESSAGE:
                    channel_id, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
                    if channel_id in self.channels:
                        self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
                        first = log_time if first is None else min(first, log_time)
                        last = log_time if last is None else max(last, log_time)
                        order.add(log_time)
                    else:
                        orphans += 1
                elif opcode == OP_ATTACHMENT:
                    self.attachment_offsets.append(offset)
                elif opcode == OP_METADATA:
                    self.metadata_offsets.append(offset)
            except (BadRecordError, struct.error):
                self._note(offset, f"damaged record at byte {offset} skipped", False)
        if orphans:
            self._note(-3, f"{orphans} messages skipped: their channel record is missing or damaged", False)
        if first is not None and last is not None:
            self.time_range = (first, last)
        self._scattered = not order.done()
        stats = self.summary_stats
        found = sum(self.counts.values()) + orphans
        if self.summary_ok and stats is not None and stats.message_count != found:
            self._note(
                -4,
                f"the summary's statistics count {stats.message_count} messages but the file holds {found}",
                False,
            )

    def _streamed_messages(self, channel_ids: set[int] | None) -> Iterator[tuple[int, int, int, int, bytes]]:
        """(log_time, channel_id, sequence, publish_time, data) in log-time order, read from the start."""
        if self._scattered and not self._chunked:
            yield from self._by_offset(channel_ids)
            return
        for m in in_time_order(self._file_order(channel_ids)):
            yield m.log_time, m.topic_id, m.sequence, m.publish_time, m.data

    def _file_order(self, channel_ids: set[int] | None) -> Iterator[RawMessage]:
        """The messages as the file holds them (topic_id is the channel id here)."""
        for offset, opcode, body in self._walk():
            if opcode != OP_MESSAGE:
                continue
            try:
                channel_id, seq, log_time, pub, data = message_record(body)
            except BadRecordError:
                self._note(offset, f"damaged message record at byte {offset} skipped", False)
                continue
            if channel_id not in self.channels or (channel_ids is not None and channel_id not in channel_ids):
                continue
            yield RawMessage(channel_id, log_time, pub, seq, data)

    def _by_offset(self, channel_ids: set[int] | None) -> Iterator[tuple[int, int, int, int, bytes]]:
        """The messages of an unchunked file in log-time order (ties in file order), each read at its offset.

        Only the (log time, offset) of each message is held: 16 bytes a message.
        """
        times, offsets = array("Q"), array("Q")
        for offset, opcode, body in self._walk():
            if opcode == OP_MESSAGE and len(body) >= 22:
                channel_id, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
                if channel_id in self.channels and (channel_ids is None or channel_id in channel_ids):
                    times.append(log_time)
                    offsets.append(offset)
        order = np.argsort(np.frombuffer(times, np.uint64), kind="stable")
        for i in order.tolist():
            offset = offsets[i]
            self.fh.seek(offset)
            head = self.fh.read(9)
            length = struct.unpack_from("<Q", head, 1)[0] if len(head) == 9 else 0
            try:
                channel_id, seq, log_time, pub, data = message_record(self.fh.read(length))
            except BadRecordError:
                self._note(offset, f"damaged message record at byte {offset} skipped", False)
                continue
            yield log_time, channel_id, seq, pub, data
