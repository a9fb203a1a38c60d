"""The ``ray`` engine: one Ray remote task per recording, on a cluster joined or a local one.

With an address the batch joins that cluster (``ray.init(address=...)``, e.g. the head's ``HOST:6379``)
and leaves it running (a cluster on 127.0.0.1 is joined as one machine, see below); every node needs
agrisort-logs with the ``ray`` extra at the driver's versions (Python, Ray, agrisort-logs), and the
recordings and the output folder at the same paths (a shared file system). Without one it starts a
local cluster of ``workers`` CPUs, bound to 127.0.0.1 only, with no dashboard, and stops it at the end.

Ray binds every server to the node's IP address, and turns a loopback node address into the machine's
outside address unless its cluster mode is off (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, its setting
for single-machine Windows and macOS installs): :func:`start_local_cluster` turns it off while it
starts the cluster, so that every listener (GCS, raylet, object manager, workers, agents) is on
127.0.0.1, and checks that the node got that address.

A task asks for one CPU, and for ``spec.num_gpus`` GPUs where it runs a detector model. A worker that
dies is retried by Ray (``max_retries``); exceptions are never retried (``retry_exceptions=False``),
and the task function turns this tool's errors into failed results anyway.

Signals stay the command line's: Ray's ``ray.init`` would install SIGTERM handlers of its own (exit 1, or
a crash dump from its C++ core), so :func:`_ray_init` keeps the handler that was there, and Ray's failure
signal handler is off. A batch stopped (SIGTERM, Ctrl-C) cancels its tasks and waits for them to end
before the driver removes their staging folders (:meth:`RayExecutor.close`).
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from agrisort_logs.batch.errors import EngineError, EngineUnavailableError
from agrisort_logs.batch.executor import EngineSettings, Executor, Finished, lost_worker
from agrisort_logs.batch.task import TaskResult, TaskSpec

__all__ = ["LOOPBACK", "RayExecutor", "available", "create", "import_ray", "start_local_cluster"]

LOOPBACK = "127.0.0.1"
"""The address a local cluster is bound to."""
_CLUSTER_MODE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
_QUIET_ENV = {
    "RAY_DISABLE_FAILURE_SIGNAL_HANDLER": "1",  # no C++ stack dump on SIGTERM (driver and cluster)
}
_CANCEL_WAIT_S = 30.0
"""How long a stopped batch waits for its cancelled tasks to end."""


def available() -> None:
    """Check that Ray is installed, without importing it.

    Raises:
        EngineUnavailableError: It is not.
    """
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise EngineUnavailableError("--engine ray needs Ray: pip install 'agrisort-logs[ray]'")


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        EngineUnavailableError: Ray is not installed.
    """
    for key, value in _QUIET_ENV.items():
        os.environ.setdefault(key, value)  # read by ray's import, and by the processes it starts
    try:
        import ray
    except ImportError as err:
        raise EngineUnavailableError(
            f"--engine ray needs Ray: pip install 'agrisort-logs[ray]' ({err})"
        ) from err
    return ray


@contextlib.contextmanager
def _single_machine() -> Iterator[Any]:
    """Ray with its cluster mode off while the block runs (the environment and Ray's constant restored)."""
    before = os.environ.get(_CLUSTER_MODE_ENV)
    os.environ[_CLUSTER_MODE_ENV] = "0"  # read when ray is first imported, and by the processes it starts
    try:
        ray = import_ray()
        constants: Any = sys.modules["ray._private.ray_constants"]
        mode = constants.ENABLE_RAY_CLUSTER
        constants.ENABLE_RAY_CLUSTER = False  # for a ray imported before the environment was set
        try:
            yield ray
        finally:
            constants.ENABLE_RAY_CLUSTER = mode
    finally:
        if before is None:
            os.environ.pop(_CLUSTER_MODE_ENV, None)
        else:
            os.environ[_CLUSTER_MODE_ENV] = before


def _ray_init(ray: Any, **kwargs: Any) -> None:
    """``ray.init(**kwargs)`` keeping this process's SIGTERM handler (Ray would replace it with its own).

    A SIGTERM while it runs goes to that handler too (the command line's: one line, exit 143); a cluster
    half started by then is stopped.
    """
    utils: Any = sys.modules["ray._private.utils"]
    constants: Any = sys.modules["ray._private.ray_constants"]
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main else None
    setter, quiet = utils.set_sigterm_handler, constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER
    utils.set_sigterm_handler = lambda handler: None
    constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER = True
    try:
        ray.init(**kwargs)
    except BaseException:
        with contextlib.suppress(Exception):
            ray.shutdown()
        raise
    finally:
        utils.set_sigterm_handler, constants.RAY_DISABLE_FAILURE_SIGNAL_HANDLER = setter, quiet
        if main and previous is not None and signal.getsignal(signal.SIGTERM) is not previous:
            signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _no_sigterm_for_children() -> Iterator[None]:
    """SIGTERM held back while the block starts processes, which keep it blocked (the mask is inherited).

    A scheduler stops a job by sending SIGTERM to its whole process group: the local cluster's processes
    (GCS, raylet, workers) would die at once, under a driver that still has to cancel its tasks and stop
    the cluster. Ray blocks SIGINT in them for the same reason. A SIGTERM sent meanwhile to the driver
    is delivered when the block ends.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


@contextlib.contextmanager
def _one_gcs_try() -> Iterator[None]:
    """Joining a cluster tries its GCS once (about 40 s), not 20 times.

    A port that answers but is no Ray head (a mistyped port) then fails instead of retrying for many
    minutes. An operator's own ``RAY_gcs_server_port_wait_time_s`` stays.
    """
    key = "RAY_gcs_server_port_wait_time_s"
    before = os.environ.get(key)
    os.environ.setdefault(key, "1")
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(key, None)


def _interruptible(call: Any, *args: Any, **kwargs: Any) -> Any:
    """A call into Ray whose interruption (Ctrl-C, the command line's SIGTERM) comes out as it is.

    A signal handler that raises while Ray's C++ core waits leaves Ray's call returning with the
    exception set, which Python reports as a SystemError caused by it.
    """
    try:
        return call(*args, **kwargs)
    except SystemError as err:
        cause = err.__cause__ or err.__context__
        if isinstance(cause, BaseException) and not isinstance(cause, Exception):
            raise cause from None
        raise


def _check_reachable(address: str, timeout_s: float = 10.0) -> None:
    """Fail at once when nothing listens at a cluster's ``HOST:PORT`` (Ray would retry for minutes).

    Raises:
        EngineError: The address has no port, or nothing answers there.
    """
    if address == "auto":  # Ray finds the cluster this machine runs
        return
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise EngineError(f"--address {address}: give the head's HOST:PORT, as `ray start --head` prints it")
    try:
        socket.create_connection((host.strip("[]") or LOOPBACK, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise EngineError(
            f"--address {address}: no Ray cluster answers there ({err.strerror or err}); "
            "check the address, or leave --address out to start a local cluster"
        ) from err


def _is_loopback(address: str) -> bool:
    """Whether a cluster address names this machine's loopback (``127.0.0.1:6379``, ``localhost:6379``)."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def start_local_cluster(num_cpus: int, temp_dir: Path | None = None, num_gpus: int | None = None) -> Any:
    """Start a local Ray cluster bound to 127.0.0.1, without a dashboard, and connect to it.

    Args:
        num_cpus: CPUs it offers (tasks at once).
        temp_dir: The folder for its session files, logs and sockets (None: Ray's default, ``RAY_TMPDIR``
            or /tmp/ray). Keep it short: Unix socket paths are limited to about 100 characters.
        num_gpus: GPUs it offers (None: those Ray finds).

    Returns:
        The ``ray`` module, connected.

    Raises:
        EngineUnavailableError: Ray is not installed.
        EngineError: The cluster cannot start, or its node is not on 127.0.0.1.
    """
    with _single_machine() as ray, _no_sigterm_for_children():
        try:
            _ray_init(
                ray,
                num_cpus=num_cpus,
                num_gpus=num_gpus,
                include_dashboard=False,
                _node_ip_address=LOOPBACK,
                _temp_dir=None if temp_dir is None else str(temp_dir),
                logging_level=logging.WARNING,
            )
        except (RuntimeError, ConnectionError, OSError, ValueError) as err:
            raise EngineError(f"cannot start a local Ray cluster ({' '.join(str(err).split())})") from err
    try:
        node_ip = ray.util.get_node_ip_address()
    except BaseException:  # a SIGTERM held back while the cluster started
        ray.shutdown()
        raise
    if node_ip != LOOPBACK:
        ray.shutdown()
        raise EngineError(f"the local Ray cluster is on {node_ip}, not on {LOOPBACK}; it was stopped")
    return ray


class RayExecutor(Executor):
    """Tasks as Ray remote tasks.

    Args:
        settings: Workers (tasks at once; for a local cluster its CPUs; default: this machine's, or the
            cluster's CPUs), retries, the cluster's address, the local cluster's temporary folder, the
            task function. A Ray connection already made in this process is used as it is (and left open).
    """

    def __init__(self, settings: EngineSettings) -> None:
        ray = import_ray()
        self._ray = ray
        self._owned = False
        self._pending: dict[Any, tuple[TaskSpec, float]] = {}
        self._refused: list[Finished] = []
        if not ray.is_initialized():
            if settings.address:
                loopback = _is_loopback(settings.address)
                _check_reachable(settings.address)
                try:
                    with _single_machine() if loopback else contextlib.nullcontext(), _one_gcs_try():
                        _ray_init(ray, address=settings.address, logging_level=logging.WARNING)
                except (RuntimeError, ConnectionError, OSError, ValueError) as err:
                    raise EngineError(
                        f"--address {settings.address}: cannot join the Ray cluster "
                        f"({' '.join(str(err).split())})"
                    ) from err
            else:
                start_local_cluster(max(1, settings.workers or os.cpu_count() or 1), settings.temp_dir)
            self._owned = True
        try:
            cpus = int(ray.cluster_resources().get("CPU", 1))
            self._gpus = float(ray.cluster_resources().get("GPU", 0))
        except BaseException:
            self.close()
            raise
        self.capacity = max(1, settings.workers or cpus)
        self._retries = max(0, settings.retries)
        self._remote = ray.remote(settings.function).options(
            num_cpus=1, max_retries=self._retries, retry_exceptions=False
        )

    @property
    def running(self) -> int:
        """Tasks submitted and not yet handed back."""
        return len(self._pending) + len(self._refused)

    def submit(self, spec: TaskSpec) -> None:
        """Start a task (asking for its GPUs; one the cluster has no GPU for fails at once, not waits)."""
        now = time.time()
        if spec.num_gpus > self._gpus:
            error = (
                f"the task asks for {spec.num_gpus:g} GPU(s) and the Ray cluster has {self._gpus:g}; "
                "run the model with --device cpu, or add GPU nodes"
            )
            result = TaskResult(spec.name, str(spec.path), "failed", error=error, error_type="EngineError")
            self._refused.append(Finished(spec, result, now, now))
            return
        remote = self._remote.options(num_gpus=spec.num_gpus) if spec.num_gpus else self._remote
        self._pending[remote.remote(spec)] = (spec, now)

    def wait(self) -> list[Finished]:
        """Block until a task has finished (Ray retries a task whose worker died meanwhile)."""
        if self._refused:
            out, self._refused = self._refused, []
            return out
        if not self._pending:
            return []
        ready, _ = _interruptible(self._ray.wait, list(self._pending), num_returns=1)
        out = []
        for ref in ready:
            spec, submitted = self._pending.pop(ref)
            out.append(Finished(spec, self._result(ref, spec, submitted), submitted, time.time()))
        return out

    def _result(self, ref: Any, spec: TaskSpec, submitted: float) -> TaskResult:
        exc = self._ray.exceptions
        try:
            result: TaskResult = _interruptible(self._ray.get, ref)
            return result
        except exc.RayTaskError as err:  # the task function itself raised (run_task returns its errors)
            cause = err.cause if isinstance(getattr(err, "cause", None), BaseException) else err
            return TaskResult(
                spec.name,
                str(spec.path),
                "failed",
                error=f"internal error ({type(cause).__name__}): {' '.join(str(cause).split())}",
                error_type=type(cause).__name__,
            )
        except exc.RayError as err:  # the worker or its node died on every try
            detail = f"Ray: {type(err).__name__}"
            return lost_worker(spec, 1 + self._retries, detail, submitted)

    def close(self, cancel: bool = False) -> None:
        """Cancel what still runs (with ``cancel``); stop the cluster if this executor started it.

        Cancelled tasks are waited for (up to 30 s), so that their staging folders can be removed after.
        """
        refs = list(self._pending)
        if cancel and refs:
            for ref in refs:
                # not force=True: Ray's core aborts the driver ("Tried to complete task that was not
                # pending") when a force-cancelled task's reply lands as it finishes; without force the
                # task gets a KeyboardInterrupt, and its process leaves its staging folder as any run does
                with contextlib.suppress(Exception):  # a task that is finishing cannot be cancelled
                    self._ray.cancel(ref, force=False)
            with contextlib.suppress(Exception):  # a cluster that is gone has nothing left to wait for
                self._ray.wait(refs, num_returns=len(refs), timeout=_CANCEL_WAIT_S)
        self._pending.clear()
        if self._owned:
            self._ray.shutdown()
            self._owned = False


def create(settings: EngineSettings) -> Executor:
    """The Ray engine."""
    return RayExecutor(settings)
