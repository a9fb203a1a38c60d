"""A batch from start to end: plan (skip what is done), run the rest on an engine, merge, report.

A batch killed at any moment loses no finished recording: each recording's outputs appear whole in
``OUT/<name>`` (see :mod:`agrisort_logs.write.outputs`) and its fingerprint is stored right after
(:mod:`agrisort_logs.batch.fingerprint`); running the same batch again skips those and redoes the rest,
then merges every done recording, so it ends with the same tables as an uninterrupted run.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from agrisort_logs.batch.errors import BatchInputError
from agrisort_logs.batch.executor import EngineSettings, Executor, create_executor, run_all
from agrisort_logs.batch.fingerprint import Fingerprint, fingerprint, outputs_complete, read_sidecar
from agrisort_logs.batch.inputs import BatchItem
from agrisort_logs.batch.lock import OutputLock
from agrisort_logs.batch.progress import Progress, ProgressMode
from agrisort_logs.batch.report import BatchReport, merge_tables
from agrisort_logs.batch.task import TaskResult, TaskSpec, attempts_path
from agrisort_logs.errors import OutputError
from agrisort_logs.pipeline.naming import output_names, same_path, summary_recording
from agrisort_logs.pipeline.process import ProcessOptions

__all__ = ["BatchOptions", "Plan", "plan_batch", "run_batch"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchOptions:
    """How a batch runs.

    Attributes:
        out: The output folder: OUT/<name> per recording, the merged tables and batch.json.
        engine: The engine's name (``local``, ``ray``).
        engine_settings: Workers, retries, the Ray address.
        force: Process every recording again, even those whose outputs are current.
        progress: How progress is shown.
        num_gpus: GPUs each task asks the engine for; None: 1 where the process options run a detector
            model on a CUDA device, else 0.
    """

    out: Path
    engine: str = "local"
    engine_settings: EngineSettings = field(default_factory=EngineSettings)
    force: bool = False
    progress: ProgressMode = "off"
    num_gpus: float | None = None


def _settings(process: ProcessOptions, opts: BatchOptions) -> dict[str, Any]:
    es = opts.engine_settings
    return {
        "engine": opts.engine,
        "workers": es.workers,
        "retries": es.retries,
        "address": es.address,
        "force": opts.force,
        "tracker": asdict(process.config),
        "rows": process.rows.as_settings(),
    }


@dataclass
class Plan:
    """What a batch does with each recording.

    Attributes:
        specs: Every recording's task, in the batch's order.
        skipped: The tasks whose outputs are current: the earlier result, and why they are skipped.
        why: Why each other task is run ("" for a first run).
        refused: The tasks not run, and why: their output folder holds another recording's outputs.
    """

    specs: list[TaskSpec]
    skipped: dict[str, tuple[TaskResult, str]] = field(default_factory=dict)
    why: dict[str, str] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)

    @property
    def todo(self) -> list[TaskSpec]:
        """The tasks to run."""
        return [s for s in self.specs if s.name not in self.skipped and s.name not in self.refused]


def _gpus(process: ProcessOptions, opts: BatchOptions) -> float:
    """The GPUs a task asks for: as given, else one for a detector model on a CUDA device."""
    if opts.num_gpus is not None:
        return opts.num_gpus
    model = getattr(process, "model", None)
    return 1.0 if model is not None and str(getattr(model, "device", "cpu")).startswith("cuda") else 0.0


def plan_batch(items: Sequence[BatchItem], process: ProcessOptions, opts: BatchOptions) -> Plan:
    """Each recording's task, and which of them are current already (skipped unless ``opts.force``).

    Raises:
        ManifestError: A recording's own row options do not fit together.
    """
    names = output_names([i.path for i in items])
    plan = Plan([])
    for item, (name, reason) in zip(items, names, strict=True):
        options = replace(process, rows=item.row_options(process.rows), progress=False)
        fp = fingerprint(item.path, options)
        spec = TaskSpec(item.path, opts.out, name, reason, options, fp, _gpus(process, opts))
        plan.specs.append(spec)
        sidecar = read_sidecar(opts.out, name)
        complete = outputs_complete(opts.out / name)
        stale = fp.differs(sidecar.get("fingerprint")) if sidecar else ""
        other = _other_recording(opts.out / name, item.path, sidecar, fp)
        if other:
            plan.refused[name] = (
                f"{opts.out / name} holds the outputs of another recording, {other}; they were kept: "
                "give this batch another --out, or remove that folder to replace them"
            )
        elif sidecar and complete and not stale and not opts.force:
            earlier = sidecar.get("result")
            result = (
                TaskResult.from_dict(earlier) if isinstance(earlier, dict) else TaskResult(name, "", "done")
            )
            plan.skipped[name] = (result, "outputs complete; same recording and settings")
        elif sidecar and complete:
            plan.why[name] = "--force" if opts.force else stale
        elif sidecar or complete:
            plan.why[name] = "the outputs of an earlier run are incomplete or were not fingerprinted"
        else:
            plan.why[name] = ""
    return plan


def _clean(spec: TaskSpec, local: bool) -> None:
    """Before a task: drop its attempt log, and (local workers) what killed runs left beside its folder."""
    from agrisort_logs.write.outputs import remove_stale

    attempts_path(spec.out, spec.name).unlink(missing_ok=True)
    if local:
        remove_stale(spec.out / spec.name)


def _other_recording(folder: Path, path: Path, sidecar: dict[str, Any] | None, fp: Fingerprint) -> str:
    """The recording whose outputs ``folder`` holds, where it is not ``path`` ("" when it is, or none).

    Its sidecar (or, without one, its summary) names the recording; one at another path whose input
    fingerprint is this one's is the same recording moved.
    """
    if not folder.is_dir():  # nothing there to keep (a sidecar left by a folder removed since)
        return ""
    if sidecar is None:
        named, moved = summary_recording(folder), False
    else:
        stored = sidecar.get("fingerprint")
        named, moved = sidecar.get("recording"), isinstance(stored, dict) and stored.get("input") == fp.input
    if not isinstance(named, str) or not named or moved or same_path(named, path):
        return ""
    return named


def _recheck(plan: Plan, report: BatchReport) -> None:
    """Before merging: each recording's folder still holds what this batch made or skipped.

    A folder that another run replaced meanwhile (``process`` into OUT, a copy) is not merged: its entry
    fails, naming why.
    """
    for spec in plan.specs:
        entry = report.entries[spec.name]
        if entry["status"] not in ("done", "skipped"):
            continue
        sidecar = read_sidecar(spec.out, spec.name)
        why = spec.fingerprint.differs(sidecar.get("fingerprint") if sidecar else None)
        if not why and not outputs_complete(spec.out / spec.name):
            why = "its outputs are incomplete"
        if why:
            report.refused(
                spec.name,
                f"{spec.out / spec.name} changed while the batch ran ({why}); it was not merged: "
                "run the batch again",
            )


def _drop_staging(todo: list[TaskSpec], local: bool) -> None:
    """After a stopped batch (its tasks stopped): remove the staging folders its tasks left."""
    from agrisort_logs.write.outputs import remove_stale

    for spec in todo:
        remove_stale(spec.out / spec.name, any_process=not local)


def _run(
    executor: Executor | None,
    opts: BatchOptions,
    todo: list[TaskSpec],
    report: BatchReport,
    progress: Progress,
) -> None:
    """Run the tasks on ``executor`` (or on a new one of ``opts.engine``, stopped at the end)."""
    own = executor is None
    try:
        ex = executor or create_executor(opts.engine, opts.engine_settings)
        progress.restart()  # the engine's start is not the recordings' time
        try:
            for done in run_all(ex, todo):
                report.finished(done)
                attempts_path(opts.out, done.spec.name).unlink(missing_ok=True)
                progress.update(done)
                report.write()
        except BaseException:
            if own:
                ex.close(cancel=True)
            raise
        if own:
            ex.close()
    finally:
        progress.close()


def run_batch(
    items: Sequence[BatchItem],
    process: ProcessOptions,
    opts: BatchOptions,
    executor: Executor | None = None,
) -> BatchReport:
    """Process every recording not done yet; merge the done ones; write batch.json.

    Args:
        items: The recordings (see :func:`~agrisort_logs.batch.inputs.gather_inputs`).
        process: The process options of every recording (each recording's own row options over them).
        opts: How the batch runs.
        executor: An engine already started (None: start ``opts.engine``, and stop it at the end).

    Returns:
        The report (also written as ``OUT/batch.json``); failed recordings are in it, never raised.

    Raises:
        BatchInputError: No recordings, or the output folder cannot be created.
        ManifestError: A recording's own row options do not fit together.
        EngineError, EngineUnavailableError: The engine cannot start.
        OutputError: batch.json or a merged table cannot be written.
        OutputBusyError: Another batch is writing into the same output folder.
    """
    if not items:
        raise BatchInputError("no recordings to process")
    out = opts.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BatchInputError(f"--out {out}: cannot create the folder ({err.strerror})") from err
    if not out.is_dir():
        raise BatchInputError(f"--out {out}: not a folder")
    with OutputLock(out):
        return _locked(items, process, opts, executor)


def _locked(
    items: Sequence[BatchItem], process: ProcessOptions, opts: BatchOptions, executor: Executor | None
) -> BatchReport:
    """:func:`run_batch` once it holds the output folder's lock."""
    out = opts.out
    plan = plan_batch(items, process, opts)
    # the largest recordings first (stable: same sizes keep the batch's order), so that the last ones to
    # run are short and the workers finish close together (longest-processing-time-first scheduling)
    todo = sorted(plan.todo, key=lambda s: -s.fingerprint.input_bytes)
    report = BatchReport(out, _settings(process, opts))
    for spec in plan.specs:
        entry = report.add(spec.name, str(spec.path))
        if spec.name in plan.skipped:
            report.skipped(spec.name, *plan.skipped[spec.name])
        elif spec.name in plan.refused:
            report.refused(spec.name, plan.refused[spec.name])
        else:
            entry["redo_reason"] = plan.why.get(spec.name) or None
    local = opts.engine == "local" or opts.engine_settings.address is None
    for spec in todo:
        _clean(spec, local)
    try:
        report.write()  # inside: a signal during this first write still ends with batch.json interrupted
        if todo:
            _run(executor, opts, todo, report, Progress(len(items), len(plan.skipped), opts.progress))
        _recheck(plan, report)
        ok = report.names("done", "skipped")
        row_maps = [s.options.rows.row_map for s in plan.specs if s.name in ok]
        report.merged = merge_tables(out, ok, [Path(p) for p in row_maps if p is not None], report.settings)
        report.end("complete")
    except BaseException:
        _drop_staging(todo, local)
        report.end("interrupted")
        try:
            report.write()
        except OutputError as err:
            log.warning("%s", err)
        raise
    report.write()
    return report
