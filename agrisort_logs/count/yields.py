"""The yield table: bunches counted per vineyard row, over one or several recordings.

:func:`yield_table` adds up bunches tables (:data:`agrisort_logs.count.bunches.BUNCHES_SCHEMA`) by row;
:func:`yield_markdown` and :func:`yield_json` render the result for people and for programs;
:func:`write_table` writes it (or a bunches table) as Parquet with the version and settings that made it.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from agrisort_logs import __version__
from agrisort_logs.count.bunches import BUNCHES_SCHEMA, bunch_cameras, conform_bunches
from agrisort_logs.count.errors import BunchesTableError
from agrisort_logs.errors import OutputError
from agrisort_logs.files import atomic_path
from agrisort_logs.finite import finite_json, finite_table
from agrisort_logs.markdown import cell as md_cell

if TYPE_CHECKING:
    from agrisort_logs.count.rowmap import RowMap

__all__ = [
    "METADATA_SETTINGS",
    "METADATA_VERSION",
    "YIELD_SCHEMA",
    "row_sort_key",
    "write_table",
    "yield_json",
    "yield_markdown",
    "yield_records",
    "yield_table",
]

METADATA_VERSION = "agrisort_logs.version"
"""Parquet file metadata key: the agrisort_logs version that wrote the file."""
METADATA_SETTINGS = "agrisort_logs.settings"
"""Parquet file metadata key: the settings that made the table, as a JSON object."""

_F32 = pa.float32()
YIELD_SCHEMA = pa.schema(
    [
        pa.field("row_id", pa.string()),
        pa.field("bunches", pa.int64()),
        pa.field("bunches_per_m", pa.float64()),
        pa.field("row_length_m", pa.float64()),
        pa.field("median_width_cm", _F32),
        pa.field("median_height_cm", _F32),
        pa.field("median_distance_m", _F32),
        pa.field("recordings", pa.list_(pa.string())),
        pa.field("sides", pa.list_(pa.string())),
        pa.field("sides_merged", pa.bool_()),
        pa.field("unassigned", pa.bool_()),
    ]
)
"""yield.parquet: one row per row id that has bunches, in natural order (``2`` before ``10``), then one row
with a null ``row_id`` and ``unassigned`` True for the bunches of no row (only when there are such).

``bunches`` counts the row's bunches over every recording and side; ``bunches_per_m`` divides it by
``row_length_m``, the row line's length in the row map (both null without a row map, or for a row it does
not hold, and on the unassigned row). The medians are over the row's bunches that have the value (null
where none has). ``recordings`` and ``sides`` list the distinct contributors, sorted. ``sides_merged`` is
True when one camera of one recording saw the row, or when every bunch of it had a world position (then
sightings of one bunch from another side or pass were merged); False otherwise: the passes' and sides'
bunches are added, so a bunch seen twice counts twice."""

_DIGITS = re.compile(r"(\d+)")


def row_sort_key(row_id: str) -> tuple[tuple[Any, ...], str]:
    """Natural order of row ids: digit runs compare as numbers (``row2`` before ``row10``)."""
    parts = _DIGITS.split(row_id)  # text at even positions, digits at odd ones
    return tuple(int(p) if i % 2 else p for i, p in enumerate(parts)), row_id


def _tables(bunches: pa.Table | Sequence[pa.Table]) -> pa.Table:
    """The bunches tables conformed and concatenated; a camera of a recording in two of them is an error."""
    tables = [bunches] if isinstance(bunches, pa.Table) else list(bunches)
    owner: dict[tuple[str | None, str | None], int] = {}
    conformed = []
    for k, table in enumerate(tables):
        table = conform_bunches(table)
        for pair in sorted(bunch_cameras(table), key=str):
            if owner.setdefault(pair, k) != k:
                raise BunchesTableError(
                    f"camera {pair[1]} of recording {pair[0]} is in bunches tables {owner[pair] + 1} and "
                    f"{k + 1}; give each recording once"
                )
        conformed.append(table)
    return pa.concat_tables(conformed) if conformed else BUNCHES_SCHEMA.empty_table()


def _median(values: list[float | None]) -> float | None:
    ok = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.median(ok)) if ok else None


def _row_length(row_map: RowMap | None, row_id: str | None) -> float | None:
    if row_map is None or row_id is None or row_id not in row_map:
        return None
    return float(row_map.length_m(row_id))


def yield_table(bunches: pa.Table | Sequence[pa.Table], row_map: RowMap | None = None) -> pa.Table:
    """Add up bunches by row, over every table given (recordings and cameras).

    One row per row id with bunches (natural order), then one row with a null ``row_id`` and
    ``unassigned`` True holding the bunches of no row, when there are any (see :data:`YIELD_SCHEMA`).
    Rows that several recordings walked add up: their counts are summed and their medians taken over all
    their bunches. A sighting with ``same_as`` set (:func:`~agrisort_logs.count.sightings.merge_sightings`)
    is not counted again; ``sides_merged`` is True where one camera of one recording saw the row, or where
    every bunch of it had a world position to merge by (else a bunch seen on two passes or from both sides
    may be counted twice).

    Args:
        bunches: One bunches table, or several (each recording's camera in one table only).
        row_map: Row lines, for ``row_length_m`` and ``bunches_per_m``; None leaves both null.

    Returns:
        A :data:`YIELD_SCHEMA` table.

    Raises:
        BunchesTableError: A table is not a bunches table, or a recording's camera is in two of them.
    """
    table = _tables(bunches)
    cols = {
        name: table.column(name).to_pylist()
        for name in (
            "row_id",
            "recording",
            "side",
            "width_cm",
            "height_cm",
            "distance_m",
            "along_m",
            "same_as",
        )
    }
    groups: dict[str | None, list[int]] = {}
    placed: dict[str | None, bool] = {}
    everyone: dict[str | None, list[int]] = {}  # the sightings merged into others included
    for i, row in enumerate(cols["row_id"]):
        placed[row] = placed.get(row, True) and cols["along_m"][i] is not None
        everyone.setdefault(row, []).append(i)
        if cols["same_as"][i] is None:  # a bunch seen again from another side or pass counts once
            groups.setdefault(row, []).append(i)
    named = sorted((r for r in groups if r is not None), key=row_sort_key)
    out: dict[str, list[Any]] = {name: [] for name in YIELD_SCHEMA.names}
    for row in [*named, *([None] if None in groups else [])]:
        idx, seen = groups[row], everyone[row]
        length = _row_length(row_map, row)
        sides = sorted({s for i in seen if (s := cols["side"][i]) is not None})
        out["row_id"].append(row)
        out["bunches"].append(len(idx))
        out["row_length_m"].append(length)
        out["bunches_per_m"].append(len(idx) / length if length else None)
        for src, dst in (
            ("width_cm", "median_width_cm"),
            ("height_cm", "median_height_cm"),
            ("distance_m", "median_distance_m"),
        ):
            out[dst].append(_median([cols[src][i] for i in idx]))
        out["recordings"].append(sorted({r for i in seen if (r := cols["recording"][i]) is not None}))
        out["sides"].append(sides)
        seen_by = {(cols["recording"][i], cols["side"][i]) for i in seen}  # each pass of each camera
        out["sides_merged"].append(len(seen_by) <= 1 or placed[row])
        out["unassigned"].append(row is None)
    return pa.Table.from_pydict(out, schema=YIELD_SCHEMA)


def _short(value: float) -> float:
    """A float32 value as the shortest decimal that reads back as it (6 significant digits)."""
    return float(f"{value:.6g}")


def yield_records(table: pa.Table) -> list[dict[str, Any]]:
    """The yield table's rows as JSON-ready dicts (float32 values rounded to 6 significant digits)."""
    floats = [f.name for f in YIELD_SCHEMA if f.type == _F32]
    records: list[dict[str, Any]] = finite_table(table).to_pylist()
    for rec in records:
        for name in floats:
            if rec.get(name) is not None:
                rec[name] = _short(rec[name])
    return records


def yield_json(table: pa.Table) -> str:
    """The yield table as JSON: ``{"rows": [...], "bunches": total, "unassigned": count}``."""
    records = yield_records(table)
    payload = {
        "rows": records,
        "bunches": sum(r["bunches"] for r in records),
        "unassigned": sum(r["bunches"] for r in records if r["unassigned"]),
    }
    return json.dumps(finite_json(payload), indent=2, allow_nan=False)


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def yield_markdown(table: pa.Table) -> str:
    """The yield table as a Markdown table, a total row last and a note on rows counted from several sides.

    Returns:
        The text, ending with a newline.
    """
    lines = [
        "| row | bunches | bunches/m | length (m) | width (cm) | height (cm) | distance (m) | recordings "
        "| sides |",
        "|" + "---|" * 9,
    ]
    records = finite_table(table).to_pylist()
    for r in records:
        lines.append(
            f"| {'(unassigned)' if r['unassigned'] else md_cell(r['row_id'])} | {r['bunches']} "
            f"| {_cell(r['bunches_per_m'], 2)} | {_cell(r['row_length_m'], 1)} "
            f"| {_cell(r['median_width_cm'], 1)} | {_cell(r['median_height_cm'], 1)} "
            f"| {_cell(r['median_distance_m'], 2)} | {md_cell(', '.join(r['recordings']))} "
            f"| {md_cell(', '.join(r['sides']))} |"
        )
    recordings = sorted({name for r in records for name in r["recordings"]})
    total = sum(r["bunches"] for r in records)
    lines.append(f"| total | {total} | | | | | | {len(recordings)} recording(s) | |")
    several = [md_cell(r["row_id"] or "(unassigned)") for r in records if not r["sides_merged"]]
    if several:
        lines.append("")
        lines.append(
            f"note: row(s) {', '.join(several)} were seen by several cameras or recordings without world "
            "positions (GNSS, a row map, depth, --camera-side); their counts are added, not merged, so a "
            "bunch seen from both sides or on two passes counts twice"
        )
    return "\n".join(lines) + "\n"


def write_table(table: pa.Table, path: Path, settings: Mapping[str, Any]) -> None:
    """Write ``table`` as Parquet, whole or not at all, with the version and settings that made it.

    The file metadata gets :data:`METADATA_VERSION` (``agrisort_logs.__version__``) and
    :data:`METADATA_SETTINGS` (``settings`` as JSON; values JSON cannot hold, paths say, are written as
    their ``str``).

    Args:
        table: The table.
        path: The file; its folder is created when missing, an earlier file there replaced.
        settings: What the table was made with (flags, inputs).

    Raises:
        OutputError: The file cannot be written.
    """
    table = finite_table(table)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_VERSION.encode()] = __version__.encode()
    meta[METADATA_SETTINGS.encode()] = json.dumps(dict(settings), sort_keys=True, default=str).encode()
    try:
        with atomic_path(path) as tmp:
            pq.write_table(table.replace_schema_metadata(meta), tmp, compression="zstd")
    except (OSError, pa.ArrowException) as err:
        raise OutputError(f"{path}: cannot write ({err}); check free space and permissions") from err
