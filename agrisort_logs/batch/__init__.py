"""``agrisort-logs batch``: many recordings processed on a local process pool or a Ray cluster, resumably.

- :mod:`~agrisort_logs.batch.inputs`: the recordings (named, found in folders, listed in manifests);
- :mod:`~agrisort_logs.batch.fingerprint`: whether a recording's outputs are current (skipped);
- :mod:`~agrisort_logs.batch.task`: one recording in a worker;
- :mod:`~agrisort_logs.batch.executor` and :mod:`~agrisort_logs.batch.engines`: the engines behind one
  small interface;
- :mod:`~agrisort_logs.batch.run`, :mod:`~agrisort_logs.batch.report`,
  :mod:`~agrisort_logs.batch.progress`: the batch, its report and merged tables, its progress display.
"""

from agrisort_logs.batch.errors import (
    BatchError,
    BatchInputError,
    EngineError,
    EngineUnavailableError,
    ManifestError,
)
from agrisort_logs.batch.executor import (
    EngineSettings,
    Executor,
    Finished,
    create_executor,
    engine_available,
    engine_names,
)
from agrisort_logs.batch.inputs import BatchItem, gather_inputs, read_manifest
from agrisort_logs.batch.report import BATCH_FILE, BatchReport
from agrisort_logs.batch.run import BatchOptions, run_batch
from agrisort_logs.batch.task import TaskResult, TaskSpec, run_task

__all__ = [
    "BATCH_FILE",
    "BatchError",
    "BatchInputError",
    "BatchItem",
    "BatchOptions",
    "BatchReport",
    "EngineError",
    "EngineSettings",
    "EngineUnavailableError",
    "Executor",
    "Finished",
    "ManifestError",
    "TaskResult",
    "TaskSpec",
    "create_executor",
    "engine_available",
    "engine_names",
    "gather_inputs",
    "read_manifest",
    "run_batch",
    "run_task",
]
