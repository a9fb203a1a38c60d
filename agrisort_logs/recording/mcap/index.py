"""What an indexed MCAP file holds, from its chunk and message indexes (or its chunks), not its Statistics.

The spec makes the Statistics record and the summary's repeated Schema and Channel records optional, and a
writer may get them wrong (rosbag2's test files have a Statistics start time that no message has). So the
counts and the time range come from the message index records that follow each chunk (one log time per
message: cheap to read, exact), and from the chunk itself where a chunk has none; a schema or channel the
summary does not repeat is found inside the chunks.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np
from mcap.records import ChunkIndex

__all__ = ["OP_MESSAGE_INDEX", "OP_SUMMARY_OFFSET", "SECTION_NAMES", "Tally", "message_index_tally"]

OP_MESSAGE_INDEX, OP_SUMMARY_OFFSET = 0x07, 0x0E
SECTION_NAMES = {
    0x03: "schemas",
    0x04: "channels",
    0x08: "chunk indexes",
    0x0A: "attachment indexes",
    0x0B: "statistics",
    0x0D: "metadata indexes",
    OP_SUMMARY_OFFSET: "summary offsets",
}
"""The summary's record kinds, by opcode, as ``inspect`` names them (in the spec's order)."""


@dataclass
class Tally:
    """Messages per channel and the first and last log time, summed over chunks."""

    counts: dict[int, int] = field(default_factory=dict)
    first: int | None = None
    last: int | None = None

    def add(self, channel_id: int, n: int, first: int, last: int) -> None:
        """Count ``n`` messages of ``channel_id`` logged from ``first`` to ``last``."""
        if n <= 0:
            return
        self.counts[channel_id] = self.counts.get(channel_id, 0) + n
        self.first = first if self.first is None else min(self.first, first)
        self.last = last if self.last is None else max(self.last, last)

    def merge(self, other: Tally) -> None:
        """Add another tally's messages."""
        for cid, n in other.counts.items():
            self.counts[cid] = self.counts.get(cid, 0) + n
        for t in (other.first, other.last):
            if t is not None:
                self.first = t if self.first is None else min(self.first, t)
                self.last = t if self.last is None else max(self.last, t)

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last), or None when no message was counted."""
        if self.first is None or self.last is None:
            return None
        return self.first, self.last


def message_index_tally(fh: BinaryIO, size: int, ci: ChunkIndex) -> Tally | None:
    """One chunk's messages from its message index records, or None where it has none or they are damaged.

    Args:
        fh: The open file.
        size: Its size in bytes.
        ci: The chunk's index record.
    """
    if not ci.message_index_offsets:
        return None
    start = min(ci.message_index_offsets.values())
    if start < 0 or ci.message_index_length <= 0 or start + ci.message_index_length > size:
        return None
    fh.seek(start)
    data = fh.read(ci.message_index_length)
    if len(data) != ci.message_index_length:
        return None
    tally = Tally()
    for cid, offset in ci.message_index_offsets.items():
        pos = offset - start
        try:
            opcode, length, channel_id, nbytes = struct.unpack_from("<BQHI", data, pos)
        except struct.error:
            return None
        if opcode != OP_MESSAGE_INDEX or channel_id != cid or 6 + nbytes > length or nbytes % 16:
            return None
        if pos + 15 + nbytes > len(data):
            return None
        n = nbytes // 16
        if n:
            times = np.frombuffer(data, dtype="<u8", count=2 * n, offset=pos + 15)[0::2]
            tally.add(cid, n, int(times.min()), int(times.max()))
    return tally
