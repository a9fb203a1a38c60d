"""MCAP records at the byte level: opcodes, parsing one record, the records of a chunk.

Records are parsed with the ``mcap`` package's record classes; only the chunk walk is ours, since the
``mcap`` readers stop at the first damaged record. A record that cannot be parsed raises
:class:`BadRecordError`, which the readers turn into a :class:`~agrisort_logs.recording.model.Damage`.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TypeVar

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment

from agrisort_logs.checksum import crc32

__all__ = [
    "FOOTER_LEN",
    "INFLATION_FLOOR",
    "MAGIC",
    "MAX_CHUNK",
    "MAX_INFLATION",
    "OP_ATTACHMENT",
    "OP_ATTACHMENT_INDEX",
    "OP_CHANNEL",
    "OP_CHUNK",
    "OP_CHUNK_INDEX",
    "OP_DATA_END",
    "OP_FOOTER",
    "OP_HEADER",
    "OP_MESSAGE",
    "OP_METADATA",
    "OP_METADATA_INDEX",
    "OP_SCHEMA",
    "OP_STATISTICS",
    "BadRecordError",
    "ChunkHead",
    "attachment_record",
    "chunk_record",
    "decompress_chunk",
    "inflation_bound",
    "inner_records",
    "message_record",
    "parse_record",
    "plausible_opcode",
    "records_end",
]

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_CHUNK_INDEX, OP_ATTACHMENT, OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x08, 0x09, 0x0B, 0x0C, 0x0F
OP_ATTACHMENT_INDEX, OP_METADATA_INDEX = 0x0A, 0x0D
FOOTER_LEN = 1 + 8 + 20
"""Length of the footer record: opcode, length, summary start, summary offset start, summary CRC."""
MAX_CHUNK = 1 << 32
"""Longest chunk record believed; a longer length is damage."""
MAX_INFLATION = 256
"""How many times its compressed size a chunk may declare (zstd and lz4 reach ~10x on real recordings)."""
INFLATION_FLOOR = 64 << 20
"""A chunk may always declare this much (a small chunk of blank frames compresses far more than 256x)."""


def plausible_opcode(opcode: int) -> bool:
    """True for the MCAP record kinds (0x01-0x0f) and the private ones (0x80-0xff)."""
    return 0x01 <= opcode <= 0x0F or opcode >= 0x80


class BadRecordError(Exception):
    """A record that cannot be parsed (becomes a :class:`~agrisort_logs.recording.model.Damage`)."""


_R = TypeVar("_R")


def parse_record(cls: type[_R], body: bytes) -> _R:
    """Parse a record body with one of the ``mcap`` record classes (``Schema``, ``Channel``...)."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        record: _R = cls.read(stream)  # type: ignore[attr-defined]
    except Exception as err:  # the record classes raise struct/unicode/EOF errors on damaged bytes
        raise BadRecordError(f"damaged {cls.__name__} record ({type(err).__name__})") from err
    if stream.count > len(body):
        raise BadRecordError(f"damaged {cls.__name__} record (fields run past its end)")
    return record


def message_record(body: bytes | memoryview) -> tuple[int, int, int, int, bytes]:
    """A message record's (channel id, sequence, log time, publish time, data)."""
    if len(body) < 22:
        raise BadRecordError("message record shorter than its header")
    channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", body, 0)
    return channel_id, sequence, log_time, publish_time, bytes(body[22:])


def records_end(data: bytes | memoryview, partial: bool) -> int:
    """Where the whole records of a chunk's (decompressed) data end, checked without keeping any.

    Raises:
        BadRecordError: (unless ``partial``, which stops quietly there) a record is cut short or of kind 0.
    """
    pos, end = 0, len(data)
    unpack = struct.Struct("<BQ").unpack_from
    while pos < end:
        if end - pos < 9:
            if partial:
                return pos
            raise BadRecordError("chunk data ends inside a record header")
        opcode, length = unpack(data, pos)
        if length > end - pos - 9 or opcode == 0:  # 0x00 is no record kind (a later one is to be skipped)
            if partial:
                return pos
            what = f"has no kind ({opcode})" if opcode == 0 else "runs past the end of its chunk"
            raise BadRecordError(f"a record {what}")
        pos += 9 + length
    return pos


def inner_records(data: bytes | memoryview, partial: bool) -> Iterator[tuple[int, memoryview]]:
    """The records inside a chunk's (decompressed) data; ``partial`` stops quietly at an incomplete one."""
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < 9:
            if partial:
                return
            raise BadRecordError("chunk data ends inside a record header")
        opcode, length = struct.unpack_from("<BQ", view, pos)
        if length > end - pos - 9:
            if partial:
                return
            raise BadRecordError("a record runs past the end of its chunk")
        yield opcode, view[pos + 9 : pos + 9 + length]
        pos += 9 + length


@dataclass
class ChunkHead:
    """A chunk record's fields; ``data`` is still compressed."""

    start: int
    end: int
    uncompressed_size: int
    crc: int
    compression: str
    data: bytes | memoryview


def chunk_record(body: bytes, partial: bool) -> ChunkHead:
    """Parse a chunk record; ``partial`` allows a chunk cut off by the end of the file."""
    try:
        start, end, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
        pos = 32
        compression = bytes(body[pos : pos + clen]).decode("utf-8")
        pos += clen
        (dlen,) = struct.unpack_from("<Q", body, pos)
        pos += 8
    except (struct.error, UnicodeDecodeError) as err:
        raise BadRecordError("damaged chunk header") from err
    if not partial and dlen > len(body) - pos:
        raise BadRecordError("chunk data runs past the end of the chunk record")
    return ChunkHead(start, end, usize, crc, compression, memoryview(body)[pos : pos + dlen])


def inflation_bound(compressed: int) -> int:
    """The most bytes a chunk of ``compressed`` bytes may declare: :data:`MAX_INFLATION` times, or a floor."""
    return max(INFLATION_FLOOR, MAX_INFLATION * compressed)


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB" if n >= 1 << 20 else f"{n} bytes"


def decompress_chunk(head: ChunkHead, partial: bool) -> bytes | memoryview:
    """A chunk's records, decompressed and (unless ``partial``) checked for size and CRC.

    A chunk that declares more than :func:`inflation_bound` allows is refused before anything is
    inflated, and none is inflated past its declared size: a few kilobytes that claim (and inflate to)
    gigabytes are a decompression bomb, or damage.

    Raises:
        BadRecordError: The chunk is damaged, implausible, or does not decompress.
    """
    size = head.uncompressed_size
    if head.compression and size > inflation_bound(len(head.data)):
        raise BadRecordError(
            f"it declares {_mib(size)} of records from {_mib(len(head.data))} compressed, more than"
            f" {MAX_INFLATION}x (a decompression bomb, or damage)"
        )
    try:
        if head.compression == "":
            data = head.data
        elif head.compression == "zstd":
            reader = zstandard.ZstdDecompressor().stream_reader(head.data, read_across_frames=True)
            data = reader.read(size + 1)
        elif head.compression == "lz4":
            data = lz4.frame.LZ4FrameDecompressor().decompress(head.data, max_length=size + 1)
        else:
            raise BadRecordError(f"unknown chunk compression {head.compression!r}")
    except (zstandard.ZstdError, RuntimeError, ValueError, OSError) as err:
        raise BadRecordError(f"chunk does not decompress ({head.compression})") from err
    if len(data) > size:
        raise BadRecordError(f"chunk inflates past the {_mib(size)} it declares")
    if not partial:
        if len(data) != size:
            raise BadRecordError("chunk decompresses to the wrong size")
        if head.crc != 0 and crc32(data) != head.crc:
            raise BadRecordError("chunk CRC mismatch")
    return data


def attachment_record(body: bytes) -> Attachment:
    """Parse an attachment record and check its CRC (which covers the record's fields).

    Raises:
        BadRecordError: The record is damaged or fails its CRC.
    """
    try:
        rec = parse_record(Attachment, body)
        # the CRC follows the data (fields a later version adds may follow it) and covers what precedes it
        end = 8 + 8 + 4 + len(rec.name.encode()) + 4 + len(rec.media_type.encode()) + 8 + len(rec.data)
        (crc,) = struct.unpack_from("<I", body, end)
    except struct.error as err:
        raise BadRecordError("damaged attachment record") from err
    if crc != 0 and crc32(body[:end]) != crc:
        raise BadRecordError("attachment CRC mismatch")
    return rec
