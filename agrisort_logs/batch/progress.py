"""The batch's progress display: a tqdm bar on a terminal, plain lines otherwise, or nothing.

It counts recordings (done, skipped, failed), the frames per second of this run (frames tracked over
the wall time since it started) and an estimate of the time left from the recordings still to do.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Literal, TextIO

from agrisort_logs.batch.executor import Finished

__all__ = ["Progress", "ProgressMode", "progress_mode"]

ProgressMode = Literal["bar", "lines", "off"]
"""How progress is shown."""


def progress_mode(enabled: bool, stream: TextIO | None = None) -> ProgressMode:
    """A bar where ``stream`` (default: standard error) is a terminal, plain lines elsewhere."""
    if not enabled:
        return "off"
    s = stream or sys.stderr
    return "bar" if s.isatty() else "lines"


def _clock(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Shows a batch's progress.

    Args:
        total: Recordings in the batch.
        skipped: Those already done (skipped), counted from the start.
        mode: How to show it.
        stream: Where (default: standard error).
    """

    def __init__(self, total: int, skipped: int, mode: ProgressMode, stream: TextIO | None = None) -> None:
        self.total, self.skipped, self.mode = total, skipped, mode
        self.stream = stream or sys.stderr
        self.done = self.failed = self.frames = 0
        self.started = time.perf_counter()
        self._bar: Any = None
        if mode == "lines" and total:
            print(
                f"batch: {total} recording(s), {skipped} already done, {total - skipped} to process",
                file=self.stream,
                flush=True,
            )

    def restart(self) -> None:
        """Count the time from now (once the engine has started)."""
        self.started = time.perf_counter()
        if self.mode == "bar" and self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                initial=self.skipped,
                unit="rec",
                desc="batch",
                file=self.stream,
                dynamic_ncols=True,
            )

    @property
    def frames_per_s(self) -> float:
        """Frames tracked per second of wall time, in this run."""
        return self.frames / max(time.perf_counter() - self.started, 1e-9)

    def eta_s(self) -> float | None:
        """The estimated seconds left (None before a first recording finished)."""
        finished = self.done + self.failed
        if not finished:
            return None
        left = self.total - self.skipped - finished
        return left * (time.perf_counter() - self.started) / finished

    def update(self, finished: Finished) -> None:
        """Count a finished recording."""
        r = finished.result
        if r.status == "done":
            self.done += 1
            self.frames += r.frames
        else:
            self.failed += 1
        if self.mode == "bar":
            if self._bar is None:
                self.restart()
            self._bar.set_postfix(
                {"frames/s": f"{self.frames_per_s:.0f}", "failed": self.failed}, refresh=False
            )
            self._bar.update(1)
        elif self.mode == "lines":
            n = self.skipped + self.done + self.failed
            eta = self.eta_s()
            what = (
                f"done in {r.finished_at - r.started_at:.1f} s"
                if r.status == "done"
                else f"FAILED: {r.error}"
            )
            print(
                f"batch: [{n}/{self.total}] {r.name} {what}; {self.frames_per_s:.0f} frames/s"
                + (f", {self.failed} failed" if self.failed else "")
                + (f", about {_clock(eta)} left" if eta is not None and n < self.total else ""),
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        """End the display."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
