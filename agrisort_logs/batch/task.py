"""One task of a batch: one recording through ``process_recording``, run inside a worker process.

:class:`TaskSpec` is what an engine ships to a worker (picklable: paths, options, the fingerprint);
:func:`run_task` runs it and returns a :class:`TaskResult`. Errors of this tool's own classes (a corrupt
recording, a missing topic) and unexpected exceptions become a failed result: they would fail again, so
the engines never retry them. Only a worker that dies (killed, out of memory) is retried by the engine.
Each attempt is noted in ``OUT/.batch/<name>.attempts`` (one line per attempt, on whichever node), so the
driver can tell how often a recording was tried.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from agrisort_logs.batch.fingerprint import STATE_DIR, Fingerprint, write_sidecar
from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.pipeline.process import ProcessOptions
from tracker import TrackerError

__all__ = ["TaskResult", "TaskSpec", "attempts_path", "count_attempts", "peak_rss_mb", "run_task"]

_OWN_ERRORS = (AgrisortLogsError, TrackerError)


@dataclass(frozen=True)
class TaskSpec:
    """One recording to process.

    Attributes:
        path: The recording.
        out: The batch's output folder; the outputs go to ``out/<name>``.
        name: The recording's output name (unique in the batch).
        name_reason: How the name was made unique ("" when it is the stem).
        options: The process options (its own row options included).
        fingerprint: The input and settings fingerprint stored once the outputs are installed.
        num_gpus: GPUs the task asks the engine for (a detector model; 0 without one).
        cv_threads: OpenCV's threads in the worker (0: OpenCV's default, one per core). A batch keeps
            every core busy with a recording each, and OpenCV's own threads would only contend with the
            other workers (on 2 cores, 1 thread a worker processes about 15% more frames per CPU second).
        decode_workers: Image-decoding threads of a task without a detector model, in place of
            ``options.decode_workers`` (0: the worker decodes on its own thread). For the same reason: a
            decoding thread lets one recording use about 1.3 cores, which a batch with a recording on
            every core has not got to spare; the CPU time per frame and the outputs are the same either
            way. A task with a model keeps ``options.decode_workers`` (decoding overlaps inference).
    """

    path: Path
    out: Path
    name: str
    name_reason: str
    options: ProcessOptions
    fingerprint: Fingerprint
    num_gpus: float = 0.0
    cv_threads: int = 1
    decode_workers: int = 0

    def worker_options(self) -> ProcessOptions:
        """The process options the worker runs the recording with (:attr:`decode_workers` applied)."""
        if self.options.model is not None:
            return self.options
        return replace(self.options, decode_workers=max(0, self.decode_workers))


@dataclass
class TaskResult:
    """What one task did.

    Attributes:
        name: The recording's output name.
        recording: The recording's path.
        status: ``done`` or ``failed``.
        error: The one-line error of a failed task.
        error_type: Its class name.
        frames: Frames decoded and tracked, over every camera.
        bunches: Bunches counted.
        process_s: ``process_recording``'s own total time.
        cpu_s: CPU time the worker process spent on it (every thread, user and system).
        started_at: When the worker started it (seconds since the epoch, the worker's clock).
        finished_at: When the worker finished it.
        attempts: How often it was started (more than 1 after a worker died).
        pid: The worker process.
        host: The worker's host name.
        peak_rss_mb: The worker process's peak resident memory so far (VmHWM), in MiB.
        truncated: The recording is cut off or damaged (read up to its last intact message).
        warnings: The warnings logged while it ran.
    """

    name: str
    recording: str
    status: str
    error: str = ""
    error_type: str = ""
    frames: int = 0
    bunches: int = 0
    process_s: float = 0.0
    cpu_s: float = 0.0
    started_at: float = 0.0
    finished_at: float = 0.0
    attempts: int = 1
    pid: int = 0
    host: str = ""
    peak_rss_mb: float = 0.0
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The result as JSON values."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TaskResult:
        """A result read back from a sidecar (unknown keys ignored)."""
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        return cls(**known)


def peak_rss_mb() -> float:
    """This process's peak resident set size (VmHWM) in MiB (0 where /proc is not there)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return 0.0


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def attempts_path(out: Path, name: str) -> Path:
    """The attempt log of ``OUT/<name>``."""
    return out / STATE_DIR / f"{name}.attempts"


def count_attempts(out: Path, name: str) -> int:
    """How often the recording was started since its attempt log was last removed."""
    try:
        return len(attempts_path(out, name).read_text(encoding="utf-8").splitlines())
    except (OSError, UnicodeDecodeError):
        return 0


def _note_attempt(spec: TaskSpec) -> int:
    path = attempts_path(spec.out, spec.name)
    line = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "at": time.time()}) + "\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a", encoding="utf-8") as fh:
            fh.write(line)
    except OSError:
        return 1
    return max(1, count_attempts(spec.out, spec.name))


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(" ".join(record.getMessage().split()))


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def run_task(spec: TaskSpec) -> TaskResult:
    """Process one recording into ``spec.out/<name>``, then store its fingerprint.

    Never raises for a failed recording: errors of this tool's classes and unexpected exceptions come
    back as a ``failed`` result (retrying would fail again). Only interruptions (KeyboardInterrupt,
    SystemExit) propagate.
    """
    from agrisort_logs.pipeline.process import process_recording

    if spec.cv_threads > 0:
        import cv2

        cv2.setNumThreads(spec.cv_threads)
    result = TaskResult(spec.name, str(spec.path), "failed", started_at=time.time())
    cpu0 = _cpu_s()
    result.attempts = _note_attempt(spec)
    result.pid, result.host = os.getpid(), socket.gethostname()
    collect = _Collect()
    logger = logging.getLogger("agrisort_logs")
    logger.addHandler(collect)
    try:
        summary = process_recording(
            spec.path, spec.out, spec.worker_options(), name=spec.name, name_reason=spec.name_reason
        )
        result.frames = sum(c.frames_decoded for c in summary.cameras)
        result.bunches = summary.bunches
        result.process_s = float(summary.timings_s.get("total", 0.0))
        result.truncated = summary.truncated
        result.status = "done"
        result.finished_at, result.cpu_s = time.time(), round(_cpu_s() - cpu0, 3)
        result.peak_rss_mb = round(peak_rss_mb(), 1)
        result.warnings = collect.lines
        sidecar = {
            "recording": str(spec.path),
            "name": spec.name,
            "fingerprint": spec.fingerprint.as_dict(),
            "result": result.as_dict(),
        }
        write_sidecar(spec.out, spec.name, sidecar)  # after the folder is installed: it is complete
    except _OWN_ERRORS as err:
        result.status, result.error, result.error_type = "failed", _one_line(err), type(err).__name__
    except Exception as err:  # a bug: reported with the recording, the batch goes on
        result.status, result.error_type = "failed", type(err).__name__
        result.error = f"internal error ({type(err).__name__}): {_one_line(err)}"
    finally:
        logger.removeHandler(collect)
    result.finished_at, result.cpu_s = time.time(), round(_cpu_s() - cpu0, 3)
    result.peak_rss_mb = round(peak_rss_mb(), 1)
    result.warnings = collect.lines
    return result
