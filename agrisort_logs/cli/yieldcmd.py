"""``agrisort-logs yield``: the bunches of processed recordings, added up per vineyard row."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agrisort_logs.errors import UsageError

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["BUNCHES_FILE", "YIELD_FILE", "bunches_files", "register", "run"]

BUNCHES_FILE = "bunches.parquet"
"""A processed folder's bunches table."""
YIELD_FILE = "yield.parquet"
"""The yield table ``--write`` writes."""
_OUTPUT_MARKERS = ("summary.json", "tracks.parquet")  # a folder with one of these was processed


def register(sub: Any) -> None:
    """Add the ``yield`` subcommand to ``sub`` (argparse's subparsers)."""
    y = sub.add_parser(
        "yield",
        help="count the bunches of processed recordings per vineyard row",
        description="Count the bunches of processed recordings per vineyard row, from each folder's "
        "bunches.parquet, and print the table (the recordings are not read again).",
        examples=[
            "agrisort-logs yield out/field",
            "agrisort-logs yield out/season --json > yield.json",
            "agrisort-logs yield out/season --write merged --row-map rows.geojson   # + bunches per metre",
        ],
    )
    y.add_argument(
        "outputs",
        nargs="+",
        type=Path,
        metavar="OUT",
        help="a processed recording's folder (with bunches.parquet), or a folder of them",
    )
    y.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")
    y.add_argument(
        "--write",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write the merged DIR/bunches.parquet and DIR/yield.parquet",
    )
    y.add_argument(
        "--row-map",
        type=Path,
        default=None,
        metavar="ROWS.geojson",
        help="GeoJSON of the row lines, for each row's length and bunches per metre",
    )
    y.set_defaults(run=run)


def _processed(folder: Path) -> bool:
    return any((folder / name).exists() for name in _OUTPUT_MARKERS)


def _in_folder(folder: Path) -> list[Path]:
    """The bunches tables of ``folder``: its own, or those of its processed sub-folders."""
    from agrisort_logs.count.errors import BunchesFileError

    own = folder / BUNCHES_FILE
    if own.is_file():
        return [own]
    if _processed(folder):
        raise BunchesFileError(f"{folder}: no {BUNCHES_FILE} in this processed folder; process it first")
    try:
        subs = sorted(d for d in folder.iterdir() if d.is_dir() and not d.name.startswith("."))
    except OSError as err:
        raise BunchesFileError(f"{folder}: cannot list the folder ({err.strerror})") from err
    found = [d / BUNCHES_FILE for d in subs if (d / BUNCHES_FILE).is_file()]
    stale = [d.name for d in subs if _processed(d) and not (d / BUNCHES_FILE).is_file()]
    if stale:
        raise BunchesFileError(
            f"{folder}: {', '.join(stale)} has no {BUNCHES_FILE}; process it first "
            "(or give the other folders one by one)"
        )
    if not found:
        raise BunchesFileError(
            f"{folder}: no {BUNCHES_FILE} here or in its sub-folders; process the recordings first "
            "(agrisort-logs process --out FOLDER)"
        )
    return found


def bunches_files(outputs: list[Path]) -> list[Path]:
    """The ``bunches.parquet`` files of processed folders, each once, in the order given.

    Each path is a processed recording's folder, a folder of them (searched one level down), or a
    ``bunches.parquet`` file.

    Raises:
        BunchesFileError: A path is missing, or a folder has no bunches table (naming it: process it first).
    """
    from agrisort_logs.count.errors import BunchesFileError

    files: dict[Path, Path] = {}
    for out in outputs:
        if out.is_file() and out.suffix == ".parquet":
            found = [out]
        elif out.is_dir():
            found = _in_folder(out)
        else:
            raise BunchesFileError(
                f"{out}: no such folder; give a processed recording's folder (agrisort-logs process writes "
                "OUT/<name>/)"
            )
        for f in found:
            files.setdefault(f.resolve(), f)
    return list(files.values())


def run(args: argparse.Namespace) -> int:
    """Print the yield table (markdown or JSON); with --write, write the merged tables too."""
    from agrisort_logs.count.bunches import read_bunches
    from agrisort_logs.count.yields import write_table, yield_json, yield_markdown, yield_table

    files = bunches_files(args.outputs)
    if args.write is not None:
        inputs = {f.resolve().parent for f in files} | {out.resolve() for out in args.outputs}
        if args.write.resolve() in inputs:
            raise UsageError(f"--write {args.write}: is an input folder; choose another folder")
        if any((args.write / marker).is_file() for marker in ("summary.json", "tracks.parquet")):
            raise UsageError(
                f"--write {args.write}: is a processed recording's folder (its tables would be replaced); "
                "choose another folder"
            )
    tables = [read_bunches(f) for f in files]
    _check_distinct(files, tables)
    row_map = None
    if args.row_map is not None:
        from agrisort_logs.count.rowmap import RowMap

        row_map = RowMap.from_geojson(args.row_map)
    import pyarrow as pa

    from agrisort_logs.count.bunches import BUNCHES_SCHEMA
    from agrisort_logs.count.sightings import merge_sightings

    # one bunch seen on two passes, or from both sides, counts once where both sightings were placed
    merged = merge_sightings(pa.concat_tables(tables) if tables else BUNCHES_SCHEMA.empty_table())
    result = yield_table(merged, row_map)
    if row_map is None:
        result = _known_lengths(result, files)
    sys.stdout.write(yield_json(result) + "\n" if args.json else yield_markdown(result))
    if args.write is not None:
        settings = {
            "command": "yield",
            "inputs": [str(f) for f in files],
            "row_map": None if args.row_map is None else str(args.row_map),
        }
        write_table(merged, args.write / BUNCHES_FILE, settings)
        write_table(result, args.write / YIELD_FILE, settings)
        print(f"outputs: {args.write / BUNCHES_FILE}, {args.write / YIELD_FILE}", file=sys.stderr)
    return 0


def _known_lengths(result: pa.Table, files: list[Path]) -> pa.Table:
    """Fill row lengths (and bunches per metre) from the processed folders' own yield tables.

    Those hold them where a row map was given when the recordings were processed.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    lengths: dict[str, float] = {}
    for f in files:
        own = f.parent / YIELD_FILE
        try:
            rows = pq.read_table(own, columns=["row_id", "row_length_m"]).to_pylist() if own.is_file() else []
        except (OSError, pa.ArrowException):
            continue  # an unreadable yield table: the lengths stay unknown, the count is unaffected
        for r in rows:
            if r["row_id"] is not None and r["row_length_m"] is not None:
                lengths.setdefault(r["row_id"], float(r["row_length_m"]))
    if not lengths:
        return result
    out = result.to_pydict()
    for k, row in enumerate(out["row_id"]):
        if out["row_length_m"][k] is None and row in lengths:
            out["row_length_m"][k] = lengths[row]
            out["bunches_per_m"][k] = out["bunches"][k] / lengths[row]
    return pa.Table.from_pydict(out, schema=result.schema)


def _check_distinct(files: list[Path], tables: list[pa.Table]) -> None:
    """UsageError when one recording's camera is in two of the files (it would be counted twice)."""
    from agrisort_logs.count.bunches import bunch_cameras

    seen: dict[tuple[str | None, str | None], Path] = {}
    for f, table in zip(files, tables, strict=True):
        for pair in sorted(bunch_cameras(table), key=str):
            first = seen.setdefault(pair, f)
            if first != f:
                raise UsageError(
                    f"recording {pair[0]} (camera {pair[1]}) is in both {first} and {f}; give each "
                    "recording once, or it is counted twice"
                )
