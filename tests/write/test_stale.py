"""Staging folders left by killed runs are removed by the next run, and only those."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agrisort_logs.write.outputs import remove_stale


def _staging(out: Path, pid: int) -> Path:
    folder = out.parent / f".{out.name}.{pid}.abc123.tmp"
    folder.mkdir(parents=True)
    (folder / "tracks.parquet").write_bytes(b"partial")
    return folder


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="zombies are read from /proc")
def test_a_dead_runs_folder_is_removed_even_while_its_process_is_a_zombie(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    child = subprocess.Popen([sys.executable, "-c", "pass"])  # never waited for: a zombie once it exits
    deadline = time.monotonic() + 30
    while Path(f"/proc/{child.pid}/stat").read_text().split(") ")[1][0] != "Z":
        assert time.monotonic() < deadline, "the child did not exit"
        time.sleep(0.05)
    os.kill(child.pid, 0)  # the signal still reaches it: only its state says it is gone
    zombie = _staging(out, child.pid)
    alive = _staging(tmp_path / "other", os.getpid())  # this run's own folder stays
    mine = _staging(out.parent / "x" / "rec", os.getpid())
    try:
        assert remove_stale(out) == [zombie]
        assert not zombie.exists() and alive.exists() and mine.exists()
    finally:
        child.wait()
