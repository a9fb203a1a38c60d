"""A ROS 1 bag read from start to end, without its index: for bags cut off mid-write.

``rosbag record`` writes the index at close, so a bag whose recorder lost power has none, and rosbags'
reader (rightly) refuses it. This reader walks the records instead (format 2.0: bag header, chunks of
connection and message records, index records), keeps every whole message, decompresses a chunk cut short
as far as it goes, and notes where the file ends. The first pass only collects connections and counts.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from pathlib import Path

import lz4.frame

from agrisort_logs.recording.model import (
    Damage,
    RawMessage,
    Recording,
    TopicInfo,
    in_time_order,
    normalise_type,
    open_checked,
)

__all__ = ["Ros1ScanRecording"]

_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_BAG_HEADER, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x03, 0x05, 0x07
_MAX_RECORD = 1 << 31


class _CutError(Exception):
    """The data ends inside a record (internal)."""


def _fields(buf: bytes | memoryview) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos, n = 0, len(buf)
    while pos < n:
        if pos + 4 > n:
            raise ValueError("header field length cut short")
        (flen,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if flen > n - pos:
            raise ValueError("header field runs past the header")
        name, sep, value = bytes(buf[pos : pos + flen]).partition(b"=")
        if not sep:
            raise ValueError("header field without '='")
        out[name.decode("utf-8", errors="replace")] = value
        pos += flen
    return out


def _records(buf: bytes | memoryview, partial: bool) -> Iterator[tuple[dict[str, bytes], memoryview]]:
    """(header fields, data) of the records in ``buf``; ``partial`` ends quietly at an incomplete one."""
    view = memoryview(buf)
    pos, n = 0, len(buf)
    while pos < n:
        try:
            if pos + 4 > n:
                raise _CutError
            (hlen,) = struct.unpack_from("<I", view, pos)
            if hlen > n - pos - 8:
                raise _CutError
            header = _fields(view[pos + 4 : pos + 4 + hlen])
            (dlen,) = struct.unpack_from("<I", view, pos + 4 + hlen)
            start = pos + 8 + hlen
            if dlen > n - start:
                raise _CutError
        except _CutError:
            if partial:
                return
            raise ValueError("a record runs past the end of its chunk") from None
        yield header, view[start : start + dlen]
        pos = start + dlen


def _time(raw: bytes) -> int:
    sec, nsec = struct.unpack("<II", raw)
    return int(sec) * 1_000_000_000 + int(nsec)


class Ros1ScanRecording(Recording):
    """A ROS 1 bag read linearly (no index needed).

    Args:
        path: The bag.
        reason: Why the indexed reader could not be used (recorded as damage).

    Raises:
        RecordingError: Not a ROS 1 bag 2.0, or no readable record at all.
    """

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__()
        self.path = path
        self.kind = "ros1"
        self.ros_version = 1
        self._fh, self._size = open_checked(path, _MAGIC, "a ROS 1 bag (format 2.0)")
        self._reason = reason
        self._topics: dict[int, TopicInfo] = {}
        self._counts: dict[int, int] = {}
        self._range: tuple[int, int] | None = None
        self._prescan()

    def _note(self, offset: int, reason: str, truncated: bool) -> None:
        if all(d.offset != offset for d in self.damage):
            self.damage.append(Damage(offset, reason, truncated))

    def _chunk(self, offset: int, header: dict[str, bytes], data: memoryview, partial: bool) -> bytes:
        comp = header.get("compression", b"none").decode("utf-8", errors="replace")
        try:
            if comp == "none":
                return bytes(data)
            if comp == "bz2":
                return bz2.BZ2Decompressor().decompress(bytes(data))
            if comp == "lz4":
                return bytes(lz4.frame.LZ4FrameDecompressor().decompress(bytes(data)))
        except (OSError, ValueError, RuntimeError, EOFError) as err:
            if not partial:
                self._note(offset, f"chunk at byte {offset} skipped: it does not decompress ({comp})", False)
                return b""
            raise ValueError(str(err)) from err
        self._note(offset, f"chunk at byte {offset} skipped: unknown compression {comp!r}", False)
        return b""

    def _walk(self) -> Iterator[tuple[int, dict[str, bytes], memoryview]]:
        """(offset, header, data) of every connection and message record, chunks opened, in file order."""
        fh = self._fh
        fh.seek(len(_MAGIC))
        pos = len(_MAGIC)
        self._note(-2, f"the bag has no usable index ({self._reason}); it was read from start to end", False)
        while True:
            head = fh.read(4)
            if not head:
                return
            if len(head) < 4:
                self._note(pos, f"file ends inside a record at byte {pos} (cut off mid-write)", True)
                return
            (hlen,) = struct.unpack("<I", head)
            if hlen > min(self._size - pos - 8, _MAX_RECORD):
                self._note(
                    pos, f"record at byte {pos} runs past the end of the file (cut off or damaged)", True
                )
                return
            try:
                header = _fields(fh.read(hlen))
                op = header.get("op", b"\xff")[0]
            except (ValueError, IndexError):
                self._note(pos, f"damaged record header at byte {pos}; reading stopped there", True)
                return
            raw_len = fh.read(4)
            if len(raw_len) < 4:
                self._note(pos, f"file ends inside a record at byte {pos} (cut off mid-write)", True)
                return
            (dlen,) = struct.unpack("<I", raw_len)
            remaining = self._size - pos - 8 - hlen
            cut = dlen > remaining
            if cut and op != _OP_CHUNK:
                self._note(pos, f"file ends inside a record at byte {pos} (cut off mid-write)", True)
                return
            data = memoryview(fh.read(min(dlen, remaining)))
            if op == _OP_CHUNK:
                try:
                    inner = self._chunk(pos, header, data, cut)
                    n = 0
                    for h, d in _records(inner, partial=cut):
                        n += 1
                        yield pos, h, d
                except ValueError as err:
                    self._note(pos, f"chunk at byte {pos} skipped: {err}", cut)
                    if cut:
                        return
                if cut:
                    self._note(
                        pos,
                        f"file ends inside the chunk at byte {pos}; its {n} whole records were kept",
                        True,
                    )
                    return
            elif op in (_OP_CONNECTION, _OP_MSG):
                yield pos, header, data
            pos += 8 + hlen + dlen

    def _connection(self, header: dict[str, bytes], data: memoryview) -> None:
        cid = struct.unpack("<I", header["conn"])[0]
        if cid in self._topics:
            return
        ch = _fields(data)
        typ = ch.get("type", b"").decode("utf-8", errors="replace")
        meta: dict[str, str] = {}
        for key in ("callerid", "latching"):
            if key in ch:
                meta[key] = ch[key].decode("utf-8", errors="replace")
        self._topics[cid] = TopicInfo(
            id=cid,
            topic=header.get("topic", ch.get("topic", b"")).decode("utf-8", errors="replace"),
            msgtype=normalise_type(typ),
            schema_name=typ,
            encoding="ros1",
            schema_encoding="ros1msg",
            definition=ch.get("message_definition", b""),
            md5=ch.get("md5sum", b"").decode("ascii", errors="replace"),
            count=0,
            metadata=meta,
        )

    def _prescan(self) -> None:
        lo: int | None = None
        hi: int | None = None
        for offset, header, data in self._walk():
            try:
                op = header["op"][0]
                if op == _OP_CONNECTION:
                    self._connection(header, data)
                else:
                    cid = struct.unpack("<I", header["conn"])[0]
                    t = _time(header["time"])
                    if cid in self._topics:
                        self._counts[cid] = self._counts.get(cid, 0) + 1
                        lo = t if lo is None else min(lo, t)
                        hi = t if hi is None else max(hi, t)
            except (KeyError, ValueError, struct.error):
                self._note(offset, f"damaged record at byte {offset} skipped", False)
        for cid, info in list(self._topics.items()):
            self._topics[cid] = TopicInfo(
                **{**info.__dict__, "count": self._counts.get(cid, 0)}  # a copy with the count
            )
        self._range = None if lo is None or hi is None else (lo, hi)

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The connections, by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message time in nanoseconds."""
        return self._range

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in time order (through a small reordering window), in one pass over the file."""
        return in_time_order(self._file_order(topic_ids))

    def _file_order(self, topic_ids: set[int] | None) -> Iterator[RawMessage]:
        for offset, header, data in self._walk():
            try:
                if header["op"][0] != _OP_MSG:
                    continue
                cid = struct.unpack("<I", header["conn"])[0]
                t = _time(header["time"])
            except (KeyError, ValueError, struct.error):
                self._note(offset, f"damaged record at byte {offset} skipped", False)
                continue
            if cid not in self._topics or (topic_ids is not None and cid not in topic_ids):
                continue
            yield RawMessage(cid, t, t, 0, bytes(data))

    def close(self) -> None:
        """Close the file."""
        self._fh.close()
