"""The batch's results: ``OUT/batch.json`` and the merged ``OUT/bunches.parquet`` and ``OUT/yield.parquet``.

``batch.json`` lists every recording with its status (``done``, ``skipped``: done by an earlier run with
the same input and settings, ``failed`` with its one-line error, ``pending`` while the batch runs or
after it was interrupted), its timings and its worker, and the batch's totals. It is rewritten (whole,
atomically) after each recording. The merged tables are made as ``agrisort-logs yield`` makes them from
the recordings' folders: their bunches concatenated, the sightings of one bunch from another side or
pass merged, then added up per row (rows that several recordings walked add up).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from agrisort_logs import __version__
from agrisort_logs.batch.executor import Finished
from agrisort_logs.batch.task import TaskResult
from agrisort_logs.files import write_atomic
from agrisort_logs.finite import finite_json

__all__ = ["BATCH_FILE", "BUNCHES_FILE", "YIELD_FILE", "BatchReport", "merge_tables"]

BATCH_FILE = "batch.json"
"""The batch's report, in OUT."""
BUNCHES_FILE = "bunches.parquet"
"""The merged bunches table, in OUT (and each recording's, in OUT/<name>)."""
YIELD_FILE = "yield.parquet"
"""The merged yield table, in OUT."""


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t))


def _entry(name: str, recording: str) -> dict[str, Any]:
    return {
        "recording": recording,
        "name": name,
        "status": "pending",
        "error": None,
        "error_type": None,
        "skip_reason": None,
        "redo_reason": None,
        "attempts": 0,
        "frames": 0,
        "bunches": 0,
        "truncated": False,
        "timings_s": {},
        "worker": {},
        "warnings": [],
    }


def _result_fields(entry: dict[str, Any], r: TaskResult) -> None:
    entry.update(
        error=r.error or None,
        error_type=r.error_type or None,
        attempts=r.attempts,
        frames=r.frames,
        bunches=r.bunches,
        truncated=r.truncated,
        warnings=list(r.warnings),
        worker={"pid": r.pid, "host": r.host, "peak_rss_mb": r.peak_rss_mb},
    )
    entry["timings_s"] = {
        "task": round(max(0.0, r.finished_at - r.started_at), 3),
        "process": round(r.process_s, 3),
        "cpu": round(r.cpu_s, 3),
        "frames_per_s": round(r.frames / r.process_s, 1) if r.process_s > 0 else 0.0,
    }


@dataclass
class BatchReport:
    """What ``OUT/batch.json`` says.

    Attributes:
        out: The batch's output folder.
        settings: The engine and options, as JSON values.
        entries: One per recording, in the batch's order, by output name.
        started_at: When the batch started (seconds since the epoch).
        state: ``running``, ``complete`` or ``interrupted``.
        merged: The merged tables' paths (once written).
        ended_at: When it ended (None while it runs).
    """

    out: Path
    settings: dict[str, Any]
    entries: dict[str, dict[str, Any]] = field(default_factory=dict)
    started_at: float = field(default_factory=time.time)
    state: str = "running"
    merged: dict[str, str] = field(default_factory=dict)
    ended_at: float | None = None

    def end(self, state: str) -> None:
        """The batch ended (``complete`` or ``interrupted``): its wall time stops."""
        self.state, self.ended_at = state, time.time()

    def add(self, name: str, recording: str) -> dict[str, Any]:
        """A new pending entry."""
        self.entries[name] = _entry(name, recording)
        return self.entries[name]

    def skipped(self, name: str, earlier: TaskResult, reason: str) -> None:
        """A recording done by an earlier run: its results as they were then."""
        entry = self.entries[name]
        _result_fields(entry, earlier)
        entry.update(status="skipped", skip_reason=reason)

    def refused(self, name: str, error: str) -> None:
        """A recording this run did not process or merge, and why."""
        self.entries[name].update(status="failed", error=error, error_type="OutputConflict")

    def finished(self, done: Finished) -> None:
        """A recording this run processed (or failed to)."""
        entry = self.entries[done.spec.name]
        _result_fields(entry, done.result)
        entry["status"] = "done" if done.result.status == "done" else "failed"
        entry["timings_s"]["overhead"] = round(done.overhead_s, 3)
        entry["timings_s"]["round_trip"] = round(done.received_at - done.submitted_at, 3)

    def names(self, *statuses: str) -> list[str]:
        """The recordings with one of these statuses, in the batch's order."""
        return [n for n, e in self.entries.items() if e["status"] in statuses]

    def totals(self) -> dict[str, Any]:
        """Counts, frames, time and memory over the batch."""
        es = list(self.entries.values())
        ran = [e for e in es if e["status"] in ("done", "failed")]
        wall = (self.ended_at or time.time()) - self.started_at
        frames = sum(e["frames"] for e in es if e["status"] == "done")
        overheads = [e["timings_s"].get("overhead", 0.0) for e in ran]
        counts = {s: sum(e["status"] == s for e in es) for s in ("done", "skipped", "failed", "pending")}
        return {
            "recordings": len(es),
            **counts,
            "frames": frames,
            "bunches": sum(e["bunches"] for e in es if e["status"] in ("done", "skipped")),
            "wall_s": round(wall, 3),
            "frames_per_s": round(frames / wall, 1) if wall > 0 else 0.0,
            "task_s": round(sum(e["timings_s"].get("task", 0.0) for e in ran), 3),
            "mean_overhead_s": round(sum(overheads) / len(overheads), 3) if overheads else 0.0,
            "peak_rss_mb": max((e["worker"].get("peak_rss_mb", 0.0) for e in ran), default=0.0),
        }

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON values."""
        return {
            "software_version": __version__,
            "state": self.state,
            "out": str(self.out),
            "started_at": _iso(self.started_at),
            "ended_at": None if self.ended_at is None else _iso(self.ended_at),
            "settings": self.settings,
            "totals": self.totals(),
            "merged": self.merged,
            "recordings": list(self.entries.values()),
        }

    def to_json(self) -> str:
        """The report as indented JSON."""
        return json.dumps(finite_json(self.as_dict()), indent=2, default=str, allow_nan=False)

    def write(self) -> None:
        """Write ``OUT/batch.json`` whole or not at all.

        Raises:
            OutputError: It cannot be written.
        """
        write_atomic(self.out / BATCH_FILE, self.to_json() + "\n", what="the batch report")


def _fill_lengths(result: pa.Table, lengths: dict[str, float]) -> pa.Table:
    """Row lengths (and bunches per metre) from the row maps the recordings were processed with."""
    if not lengths:
        return result
    out = result.to_pydict()
    for k, row in enumerate(out["row_id"]):
        if out["row_length_m"][k] is None and row in lengths and lengths[row] > 0:
            out["row_length_m"][k] = lengths[row]
            out["bunches_per_m"][k] = out["bunches"][k] / lengths[row]
    return pa.Table.from_pydict(out, schema=result.schema)


def merge_tables(
    out: Path, names: list[str], row_maps: list[Path], settings: dict[str, Any]
) -> dict[str, str]:
    """Write ``OUT/bunches.parquet`` and ``OUT/yield.parquet`` over the recordings ``OUT/<name>``.

    Args:
        out: The batch's output folder.
        names: The recordings' output names (done or skipped).
        row_maps: The row maps they were processed with (for the rows' lengths; the first one naming a
            row wins).
        settings: What made them, for the tables' metadata.

    Returns:
        The two tables' paths.

    Raises:
        BunchesFileError: A recording's bunches table cannot be read.
        RowMapError: A row map cannot be read.
        OutputError: A table cannot be written.
    """
    from agrisort_logs.count.bunches import BUNCHES_SCHEMA, read_bunches
    from agrisort_logs.count.rowmap import RowMap
    from agrisort_logs.count.sightings import merge_sightings
    from agrisort_logs.count.yields import write_table, yield_table

    tables = [read_bunches(out / name / BUNCHES_FILE) for name in names]
    merged = merge_sightings(pa.concat_tables(tables) if tables else BUNCHES_SCHEMA.empty_table())
    lengths: dict[str, float] = {}
    for path in dict.fromkeys(row_maps):
        rm = RowMap.from_geojson(path)
        for row in rm.row_ids:
            lengths.setdefault(row, float(rm.length_m(row)))
    result = _fill_lengths(yield_table(merged), lengths)
    meta = {"command": "batch", "inputs": [str(out / n / BUNCHES_FILE) for n in names], **settings}
    write_table(merged, out / BUNCHES_FILE, meta)
    write_table(result, out / YIELD_FILE, meta)
    return {"bunches": str(out / BUNCHES_FILE), "yield": str(out / YIELD_FILE)}
