"""The one place where non-finite numbers become nulls: before any table is written or merged, and any JSON.

A NaN or an infinity in a table (a size over a focal length near zero, NaN as pandas writes a missing
value) means "unknown"; Parquet would keep it, and JSON has no way to write it (``Infinity`` is not
JSON). Every table this tool writes goes through :func:`finite_table` (and every bunches table it reads),
every JSON document through :func:`finite_json`.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import pyarrow as pa
import pyarrow.compute as pc

__all__ = ["finite_json", "finite_table"]

T = TypeVar("T", pa.Table, pa.RecordBatch)


def finite_table(table: T) -> T:
    """``table`` with each NaN and infinite value of its floating-point columns made null."""
    for i, f in enumerate(table.schema):
        if not pa.types.is_floating(f.type):
            continue
        column = table.column(i)
        finite = pc.is_finite(column)
        if column.null_count == len(column) or pc.all(finite).as_py() is not False:
            continue  # all finite (or null): as it is
        table = table.set_column(i, f, pc.if_else(finite, column, pa.scalar(None, f.type)))
    return table


def finite_json(value: Any) -> Any:
    """``value`` (JSON values: dicts, lists, numbers, text) with each NaN and infinite float made None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value
