"""CRC-32 (the zlib polynomial, as MCAP uses it), with ISA-L's implementation where it is installed.

``isal`` computes the same checksum as :func:`zlib.crc32` several times faster (about 0.2 ms instead of
0.8-2 ms for a 2.7 MB raw 1280x720 frame on the benchmark machine), and every chunk of a recording is
checked on reading and checksummed on writing; without it, :func:`zlib.crc32` is used.
"""

from __future__ import annotations

__all__ = ["crc32"]

try:
    from isal.isal_zlib import crc32 as _crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives the same values
    from zlib import crc32 as _crc32


def crc32(data: bytes | bytearray | memoryview, value: int = 0) -> int:
    """The CRC-32 of ``data``, continuing from ``value`` (as :func:`zlib.crc32`)."""
    return _crc32(data, value)
