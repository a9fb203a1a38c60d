"""The batch's progress display: a bar on a terminal, plain lines elsewhere, nothing when hidden."""

from __future__ import annotations

import io
import time
from pathlib import Path

from agrisort_logs.batch import Finished, TaskResult, TaskSpec
from agrisort_logs.batch.fingerprint import Fingerprint
from agrisort_logs.batch.progress import Progress, progress_mode
from agrisort_logs.pipeline.process import ProcessOptions


def _finished(name: str, status: str = "done", frames: int = 100) -> Finished:
    spec = TaskSpec(Path(f"/r/{name}.mcap"), Path("/out"), name, "", ProcessOptions(), Fingerprint("i", "s"))
    now = time.time()
    result = TaskResult(
        name, str(spec.path), status, error="broken" if status != "done" else "", frames=frames
    )
    result.started_at, result.finished_at = now - 2.0, now
    return Finished(spec, result, now - 2.5, now)


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_mode_follows_the_terminal() -> None:
    assert progress_mode(True, _Tty()) == "bar"
    assert progress_mode(True, io.StringIO()) == "lines"
    assert progress_mode(False, _Tty()) == "off"


def test_plain_lines_count_recordings_frames_and_time_left() -> None:
    stream = io.StringIO()
    p = Progress(4, 1, "lines", stream)
    p.restart()
    p.update(_finished("a"))
    p.update(_finished("b", "failed", 0))
    p.update(_finished("c"))
    p.close()
    lines = stream.getvalue().splitlines()
    assert lines[0] == "batch: 4 recording(s), 1 already done, 3 to process"
    assert (
        lines[1].startswith("batch: [2/4] a done in 2.0 s;") and "frames/s" in lines[1] and "left" in lines[1]
    )
    assert "[3/4] b FAILED: broken" in lines[2] and "1 failed" in lines[2]
    assert lines[3].startswith("batch: [4/4] c done") and "left" not in lines[3]
    assert p.frames == 200 and p.done == 2 and p.failed == 1


def test_the_bar_counts_skipped_ones_from_the_start() -> None:
    stream = _Tty()
    p = Progress(3, 1, "bar", stream)
    p.update(_finished("a"))
    p.close()
    assert "2/3" in stream.getvalue() and "frames/s" in stream.getvalue()


def test_hidden_progress_prints_nothing() -> None:
    stream = io.StringIO()
    p = Progress(2, 0, "off", stream)
    p.update(_finished("a"))
    p.close()
    assert stream.getvalue() == ""
