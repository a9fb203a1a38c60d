"""Freed memory goes back to the operating system between the stages of a run."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from agrisort_logs.pipeline.memory import release_freed_memory


def _resident_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_heap_pages_freed_in_the_middle_go_back() -> None:
    blocks = [np.ones(12_000) for _ in range(800)]  # 96 KB each: from the heap, not mapped alone (77 MB)
    pin = np.ones(12_000)  # above them: the heap's top stays in use, so free() alone trims nothing
    del blocks
    before = _resident_mb()
    assert release_freed_memory()
    after = _resident_mb()
    assert before - after > 40, (before, after)
    assert pin.sum() == 12_000
