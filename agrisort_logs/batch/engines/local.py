"""The ``local`` engine: worker processes on this machine (``concurrent.futures``, spawn context).

Each of the ``workers`` slots is a one-process :class:`~concurrent.futures.ProcessPoolExecutor`, reused
from task to task: a worker that dies (killed, out of memory) breaks only its own pool, so exactly its
task is retried, in a fresh pool, up to ``retries`` times; the tasks of the other slots go on. Workers
die with the driver (``PR_SET_PDEATHSIG`` on Linux), so that a killed batch leaves no worker behind
finishing a recording. They ignore Ctrl-C (the driver stops them): a stopped batch sends them SIGTERM,
which interrupts the recording being processed (its partial outputs are dropped) and ends the worker.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from types import FrameType

from agrisort_logs.batch.executor import EngineSettings, Executor, Finished, TaskFunction, lost_worker
from agrisort_logs.batch.task import TaskResult, TaskSpec
from agrisort_logs.stderr import LockedStderrHandler

__all__ = ["LocalExecutor", "create"]

_PR_SET_PDEATHSIG = 1


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _init_worker(parent: int) -> None:
    """In each worker: die with the driver, leave Ctrl-C to the driver, warnings like the CLI's."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the driver died before the line above
            os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(
        level=logging.WARNING,
        format="agrisort-logs: warning: %(message)s",
        handlers=[LockedStderrHandler()],
    )


def _call(function: TaskFunction, spec: TaskSpec) -> TaskResult:
    """Run a task in a worker; SIGTERM meanwhile interrupts it (dropping its outputs) and ends the worker."""
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return function(spec)
    except KeyboardInterrupt:
        os._exit(143)  # the driver is stopping: nothing to send back
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass
class _Slot:
    pool: ProcessPoolExecutor | None = None
    future: Future[TaskResult] | None = None
    spec: TaskSpec | None = None
    tries: int = 0
    submitted_at: float = 0.0


class LocalExecutor(Executor):
    """Tasks on ``workers`` local worker processes.

    Args:
        settings: Workers (default: this machine's CPUs), retries, the task function (picklable).
    """

    def __init__(self, settings: EngineSettings) -> None:
        self.capacity = max(1, settings.workers or os.cpu_count() or 1)
        self.retries = max(0, settings.retries)
        self.function: TaskFunction = settings.function
        self._slots = [_Slot() for _ in range(self.capacity)]
        self._context = multiprocessing.get_context("spawn")

    @property
    def running(self) -> int:
        """Tasks submitted and not yet handed back."""
        return sum(s.spec is not None for s in self._slots)

    def _start(self, slot: _Slot) -> None:
        assert slot.spec is not None
        if slot.pool is None:
            slot.pool = ProcessPoolExecutor(
                1, mp_context=self._context, initializer=_init_worker, initargs=(os.getpid(),)
            )
        slot.tries += 1
        slot.future = slot.pool.submit(_call, self.function, slot.spec)

    def submit(self, spec: TaskSpec) -> None:
        """Start a task in a free slot."""
        slot = next(s for s in self._slots if s.spec is None)
        slot.spec, slot.tries, slot.submitted_at = spec, 0, time.time()
        self._start(slot)

    def _finish(self, slot: _Slot, result: TaskResult) -> Finished:
        assert slot.spec is not None
        done = Finished(slot.spec, result, slot.submitted_at, time.time())
        slot.spec, slot.future = None, None
        return done

    def wait(self) -> list[Finished]:
        """Block until a task has finished; a task whose worker died is started again meanwhile."""
        out: list[Finished] = []
        while not out and self.running:
            futures = {s.future: s for s in self._slots if s.future is not None}
            done, _ = wait_futures(list(futures), return_when=FIRST_COMPLETED)
            for future in done:
                slot = futures[future]
                assert slot.spec is not None
                try:
                    out.append(self._finish(slot, future.result()))
                except BrokenProcessPool:
                    self._drop_pool(slot)
                    if slot.tries <= self.retries:
                        self._start(slot)
                    else:
                        result = lost_worker(slot.spec, slot.tries, "", slot.submitted_at)
                        out.append(self._finish(slot, result))
                except Exception as err:  # the task could not be sent (not picklable): it would fail again
                    result = TaskResult(
                        slot.spec.name,
                        str(slot.spec.path),
                        "failed",
                        error=f"internal error ({type(err).__name__}): {' '.join(str(err).split())}",
                        error_type=type(err).__name__,
                    )
                    out.append(self._finish(slot, result))
        return out

    def _drop_pool(self, slot: _Slot, cancel: bool = False) -> None:
        pool, slot.pool = slot.pool, None
        if pool is None:
            return
        if cancel:
            # ProcessPoolExecutor cannot stop a running call: stop its (one) worker process instead
            processes = list(getattr(pool, "_processes", {}).values())
            for p in processes:
                with contextlib.suppress(OSError, ValueError):
                    p.terminate()  # SIGTERM: KeyboardInterrupt in the task, which drops its partial outputs
            for p in processes:
                p.join(30)
                if p.is_alive():
                    p.kill()
                    p.join(5)
        pool.shutdown(wait=not cancel, cancel_futures=True)

    def close(self, cancel: bool = False) -> None:
        """Stop every worker (with ``cancel``, the running tasks too)."""
        for slot in self._slots:
            self._drop_pool(slot, cancel=cancel)
            slot.spec, slot.future = None, None


def create(settings: EngineSettings) -> Executor:
    """The local engine."""
    return LocalExecutor(settings)
