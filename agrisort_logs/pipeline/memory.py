"""Freed memory given back to the operating system between the stages of a run.

A long recording's run frees most of what one stage built before the next starts (the forward pass's
decoded frames and queues, the alignment's solver, the stitching's blocks). glibc's allocator keeps
freed heap pages mapped, and raises its threshold for mapping large blocks on their own whenever one
is freed, so numpy arrays of a few MB then come from the heap too: the resident memory stays near the
sum of the stages' peaks, not their maximum. ``malloc_trim`` hands the free pages back.
"""

from __future__ import annotations

import ctypes
import sys

__all__ = ["release_freed_memory"]


def release_freed_memory() -> bool:
    """Return the C allocator's free pages to the operating system (glibc's ``malloc_trim(0)``).

    Safe at any moment; it costs about 15 ms where 140 MB of a 280 MB heap were freed in small blocks.

    Returns:
        Whether memory was released (False where the C library has no ``malloc_trim``: not Linux,
        or a C library other than glibc).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        trim = ctypes.CDLL(None).malloc_trim  # the process's own C library
    except (OSError, AttributeError):
        return False
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return bool(trim(0))
