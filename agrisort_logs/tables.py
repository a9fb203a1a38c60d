"""Parquet tables for analysts: tracks and detections, one row per box per frame, streamed in row groups."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from agrisort_logs.errors import OutputError
from agrisort_logs.files import temp_beside

__all__ = ["DETECTIONS_SCHEMA", "TRACKS_SCHEMA", "TableWriter"]

_BOX = [
    pa.field("x", pa.float32()),
    pa.field("y", pa.float32()),
    pa.field("w", pa.float32()),
    pa.field("h", pa.float32()),
    pa.field("score", pa.float32()),
]
_KEY = [
    pa.field("recording", pa.string()),
    pa.field("image_topic", pa.string()),
    pa.field("frame_index", pa.int64()),
    pa.field("stamp_ns", pa.int64()),
]
TRACKS_SCHEMA = pa.schema([*_KEY, pa.field("track_id", pa.int64()), *_BOX, pa.field("state", pa.string())])
"""tracks.parquet: x, y, w, h in pixels with a top-left origin; state is ``matched`` or ``coasting``."""
DETECTIONS_SCHEMA = pa.schema([*_KEY, *_BOX, pa.field("class_id", pa.string())])
"""detections.parquet: the detections the tracker was given."""


class TableWriter:
    """Appends rows and writes them as Parquet row groups; the file appears at ``commit``.

    Args:
        path: Final path.
        schema: The table's schema.
        rows_per_group: Rows buffered before a row group is written (bounds memory).
    """

    def __init__(self, path: Path, schema: pa.Schema, rows_per_group: int = 16384) -> None:
        self.path = path
        self.schema = schema
        self.rows = 0
        self._limit = rows_per_group
        self._cols: dict[str, list[Any]] = {name: [] for name in schema.names}
        self.tmp = temp_beside(path)
        try:
            self._writer: pq.ParquetWriter | None = pq.ParquetWriter(self.tmp, schema, compression="zstd")
        except (OSError, pa.ArrowException) as err:
            self.tmp.unlink(missing_ok=True)
            raise OutputError(f"{path}: cannot write ({err})") from err

    def append(self, **columns: list[Any]) -> None:
        """Append rows given column by column (equal lengths; every schema column)."""
        n = -1
        for name in self.schema.names:
            values = columns[name]
            if n >= 0 and len(values) != n:
                raise OutputError(f"{self.path}: column {name} has {len(values)} values, expected {n}")
            n = len(values)
            self._cols[name].extend(values)
        self.rows += max(n, 0)
        if len(self._cols[self.schema.names[0]]) >= self._limit:
            self._flush()

    def _flush(self) -> None:
        if self._writer is None or not self._cols[self.schema.names[0]]:
            return
        batch = pa.RecordBatch.from_pydict(self._cols, schema=self.schema)
        self._writer.write_batch(batch)
        self._cols = {name: [] for name in self.schema.names}

    def commit(self) -> None:
        """Write what is buffered, close, and move the file to its final name.

        Raises:
            OutputError: The file cannot be written.
        """
        try:
            self._flush()
            if self._writer is not None:
                self._writer.close()
                self._writer = None
            os.replace(self.tmp, self.path)
        except (OSError, pa.ArrowException) as err:
            self.abort()
            raise OutputError(f"{self.path}: cannot write ({err}); check free space and permissions") from err

    def abort(self) -> None:
        """Drop the partial file."""
        if self._writer is not None:
            with contextlib.suppress(OSError, pa.ArrowException):
                self._writer.close()
            self._writer = None
        self.tmp.unlink(missing_ok=True)
