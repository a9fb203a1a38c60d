"""The one small interface every batch engine implements, and how engines are found by name.

An engine is a module in :mod:`agrisort_logs.batch.engines` with a ``create(settings) -> Executor``
function; its module name is the engine's name (``--engine NAME``), so adding one (Dask, a job queue)
touches that module only. An :class:`Executor` runs :class:`~agrisort_logs.batch.task.TaskSpec` s on
workers, at most :attr:`Executor.capacity` at once, retrying a task whose worker died up to
``settings.retries`` times; :func:`run_all` keeps it fed and yields each task as it finishes.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from agrisort_logs.batch.errors import EngineUnavailableError
from agrisort_logs.batch.task import TaskResult, TaskSpec, count_attempts, run_task

__all__ = [
    "EngineSettings",
    "Executor",
    "Finished",
    "TaskFunction",
    "create_executor",
    "engine_available",
    "engine_names",
    "lost_worker",
    "run_all",
]

TaskFunction = Callable[[TaskSpec], TaskResult]
"""What a worker runs for a task (:func:`~agrisort_logs.batch.task.run_task`; tests wrap it)."""


@dataclass(frozen=True)
class EngineSettings:
    """How an engine runs the tasks.

    Attributes:
        workers: Tasks at once (None: the engine's default: this machine's CPUs, or a Ray cluster's).
        retries: How often a task whose worker died is run again.
        address: A Ray cluster to join (None: start a local one).
        temp_dir: The folder for a local Ray cluster's session files (None: Ray's default).
        function: What a worker runs for a task.
    """

    workers: int | None = None
    retries: int = 2
    address: str | None = None
    temp_dir: Path | None = None
    function: TaskFunction = run_task


@dataclass(frozen=True)
class Finished:
    """A task that finished: its result and when the driver sent it off and got it back.

    Attributes:
        spec: The task.
        result: What it did (a worker that died every time gives a failed result).
        submitted_at: When the driver submitted it (``time.time()``).
        received_at: When the driver got its result.
    """

    spec: TaskSpec
    result: TaskResult
    submitted_at: float
    received_at: float

    @property
    def overhead_s(self) -> float:
        """The time the engine added: the round trip minus the time the worker spent on the task.

        After a retry the dead attempts count as overhead too.
        """
        worked = max(0.0, self.result.finished_at - self.result.started_at)
        return max(0.0, self.received_at - self.submitted_at - worked)


class Executor(ABC):
    """Runs tasks on workers and hands back each one as it finishes.

    Attributes:
        capacity: How many tasks it runs at once (the driver submits no more than that).
    """

    capacity: int = 1

    @abstractmethod
    def submit(self, spec: TaskSpec) -> None:
        """Start a task (only while :attr:`running` is below :attr:`capacity`)."""

    @abstractmethod
    def wait(self) -> list[Finished]:
        """Block until at least one task has finished; return every finished one (none if none runs)."""

    @property
    @abstractmethod
    def running(self) -> int:
        """Tasks submitted and not yet handed back."""

    @abstractmethod
    def close(self, cancel: bool = False) -> None:
        """Stop the workers; with ``cancel``, stop the running tasks too (their outputs are dropped)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(cancel=kind is not None)


def lost_worker(spec: TaskSpec, tries: int, detail: str, started_at: float) -> TaskResult:
    """The failed result of a task whose worker died on every try."""
    attempts = max(tries, count_attempts(spec.out, spec.name))
    now = time.time()
    return TaskResult(
        spec.name,
        str(spec.path),
        "failed",
        error=(
            f"the worker process died (killed, or out of memory) on each of {attempts} attempt(s); "
            f"{detail}".rstrip("; ")
        ),
        error_type="WorkerDied",
        started_at=started_at,
        finished_at=now,
        attempts=attempts,
    )


def engine_names() -> list[str]:
    """The engines there are: the modules of :mod:`agrisort_logs.batch.engines`."""
    from agrisort_logs.batch import engines

    return sorted(m.name for m in pkgutil.iter_modules(engines.__path__) if not m.name.startswith("_"))


def engine_available(engine: str) -> None:
    """Check that the engine exists and what it needs is installed (its ``available()``, if it has one).

    Raises:
        EngineUnavailableError: No such engine, or what it needs is not installed.
    """
    if engine not in engine_names():
        raise EngineUnavailableError(f"no engine {engine!r}; the engines are {', '.join(engine_names())}")
    module = importlib.import_module(f"agrisort_logs.batch.engines.{engine}")
    check = getattr(module, "available", None)
    if check is not None:
        check()


def create_executor(engine: str, settings: EngineSettings) -> Executor:
    """Start the engine named ``engine``.

    Raises:
        EngineUnavailableError: No such engine, or what it needs is not installed.
        EngineError: It cannot start.
    """
    engine_available(engine)
    module = importlib.import_module(f"agrisort_logs.batch.engines.{engine}")
    executor: Executor = module.create(settings)
    return executor


def run_all(executor: Executor, specs: Iterable[TaskSpec]) -> Iterator[Finished]:
    """Run every task, at most ``executor.capacity`` at once; yield each as it finishes."""
    queue = deque(specs)
    while queue or executor.running:
        while queue and executor.running < max(1, executor.capacity):
            executor.submit(queue.popleft())
        yield from executor.wait()
