"""The recordings of a batch: from recordings named, folders searched for them, and manifests.

A recording is an ``.mcap`` file, a ROS 1 ``.bag`` file or a ROS 2 bag folder (a folder with a
``metadata.yaml``, taken whole: never searched inside). A folder is searched recursively for recordings,
skipping hidden folders, processed output folders (with ``summary.json`` and ``tracks.parquet``) and the
batch's own output folder. A manifest (``.csv`` with a header row, or ``.yaml``: a list, or a mapping with
a ``recordings`` list) names one recording per entry (``path``, relative to the manifest's folder) with
optional row options of its own (:data:`MANIFEST_KEYS`).
"""

from __future__ import annotations

import csv
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from agrisort_logs.batch.errors import BatchInputError, ManifestError
from agrisort_logs.pipeline.sensors import RowOptions
from agrisort_logs.recording.opening import natural_key

__all__ = [
    "MANIFEST_KEYS",
    "MANIFEST_SUFFIXES",
    "RECORDING_SUFFIXES",
    "BatchItem",
    "find_recordings",
    "gather_inputs",
    "read_manifest",
]

log = logging.getLogger(__name__)

RECORDING_SUFFIXES = (".mcap", ".bag")
"""File recordings a folder is searched for (ROS 2 bag folders are found by their ``metadata.yaml``)."""
MANIFEST_SUFFIXES = (".csv", ".yaml", ".yml")
"""Inputs read as manifests."""
MANIFEST_KEYS = ("path", "row_id", "rows", "row_topic", "gnss_topic", "row_map", "camera_side", "depth_topic")
"""A manifest entry's keys (CSV columns): the recording and the row options it overrides."""
_PATH_KEYS = ("rows", "row_map")  # row options that are files, relative to the manifest
_ROW_FIELDS = {"rows": "rows_csv"}  # manifest key -> RowOptions field where the names differ


@dataclass(frozen=True)
class BatchItem:
    """One recording of a batch.

    Attributes:
        path: The recording (a file, or a ROS 2 bag folder).
        rows: Row options of its own (RowOptions field names), over the batch's.
        source: Where it was named (the input, or ``manifest.csv line 3``), for messages.
    """

    path: Path
    rows: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""

    def row_options(self, base: RowOptions) -> RowOptions:
        """The batch's row options with this recording's own over them.

        Raises:
            ManifestError: A file named does not exist, or the options do not fit together.
        """
        opts = replace(base, **dict(self.rows)) if self.rows else base
        where = self.source or str(self.path)
        for key, path in (("rows", opts.rows_csv), ("row_map", opts.row_map)):
            if path is not None and not Path(path).is_file():
                raise ManifestError(f"{where}: {key} {path}: no such file")
        if opts.row_map is not None and not opts.gnss_topic:
            raise ManifestError(f"{where}: a row_map needs a gnss_topic (the robot's NavSatFix topic)")
        if opts.camera_side not in (None, "left", "right"):
            raise ManifestError(f"{where}: camera_side must be left or right, got {opts.camera_side!r}")
        return opts


def _is_bag_folder(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


def _is_output_folder(path: Path) -> bool:
    return (path / "summary.json").is_file() and (path / "tracks.parquet").is_file()


def find_recordings(folder: Path, skip: Iterable[Path] = ()) -> list[Path]:
    """The recordings under ``folder``, in natural order, each ROS 2 bag folder as one recording.

    Args:
        folder: The folder to search (recursively).
        skip: Folders not to search (the batch's output folder).

    Raises:
        BatchInputError: The folder cannot be listed.
    """
    skipped = {Path(p).resolve() for p in skip}
    found: list[Path] = []

    def fail(err: OSError) -> None:
        raise BatchInputError(f"{err.filename}: cannot list the folder ({err.strerror})")

    for root, dirs, files in os.walk(folder, onerror=fail):
        here = Path(root)
        keep = []
        for d in sorted(dirs, key=lambda n: natural_key(Path(n))):
            sub = here / d
            if d.startswith(".") or sub.resolve() in skipped or _is_output_folder(sub):
                continue
            if _is_bag_folder(sub):
                found.append(sub)
            else:
                keep.append(d)
        dirs[:] = keep
        for f in sorted(files, key=lambda n: natural_key(Path(n))):
            if not f.startswith(".") and Path(f).suffix.lower() in RECORDING_SUFFIXES:
                found.append(here / f)
    return sorted(found, key=lambda p: [natural_key(Path(part)) for part in p.relative_to(folder).parts])


def _entry(raw: Mapping[str, Any], base: Path, where: str) -> BatchItem:
    """A manifest entry as a BatchItem (paths relative to the manifest's folder)."""
    unknown = sorted(str(k) for k in raw if k not in MANIFEST_KEYS)
    if unknown:
        raise ManifestError(
            f"{where}: unknown key(s) {', '.join(unknown)}; the keys are {', '.join(MANIFEST_KEYS)}"
        )
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if value is None or (isinstance(value, str) and value == "" and key != "depth_topic"):
            continue
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise ManifestError(f"{where}: {key} must be a text value, got {value!r}")
        values[str(key)] = str(value)
    path = values.pop("path", None)
    if not path:
        raise ManifestError(f"{where}: no path (the recording)")
    rows: dict[str, Any] = {}
    for key, value in values.items():
        rows[_ROW_FIELDS.get(key, key)] = base / value if key in _PATH_KEYS else value
    return BatchItem(base / path, rows, where)


def _yaml_entries(manifest: Path, text: str) -> list[tuple[Any, str]]:
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        doc = YAML(typ="safe", pure=True).load(text)
    except YAMLError as err:
        raise ManifestError(f"{manifest}: not YAML ({' '.join(str(err).split())})") from err
    if isinstance(doc, dict) and set(doc) == {"recordings"}:
        doc = doc["recordings"]
    if not isinstance(doc, list):
        raise ManifestError(
            f"{manifest}: expected a list of recordings (or a mapping with a recordings list)"
        )
    return [(e, f"{manifest} entry {k}") for k, e in enumerate(doc, start=1)]


def _csv_entries(manifest: Path, text: str) -> list[tuple[Any, str]]:
    numbered = [
        (k, ln) for k, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")
    ]
    try:
        rows = list(csv.reader([ln for _, ln in numbered]))
    except csv.Error as err:
        raise ManifestError(f"{manifest}: not CSV ({err})") from err
    header = [h.strip() for h in rows[0]] if rows else []
    if "path" not in header:
        raise ManifestError(f"{manifest}: no header row with a path column ({', '.join(MANIFEST_KEYS)})")
    out: list[tuple[Any, str]] = []
    for (k, _), row in zip(numbered[1:], rows[1:], strict=True):
        if len(row) > len(header):
            raise ManifestError(f"{manifest} line {k}: more cells than the header has columns")
        cells = {key: (v.strip() or None) for key, v in zip(header, row, strict=False)}  # empty: not given
        out.append((cells, f"{manifest} line {k}"))
    return out


def read_manifest(manifest: Path) -> list[BatchItem]:
    """The recordings a manifest names, with their own row options.

    Raises:
        ManifestError: The manifest cannot be read, or an entry is malformed.
    """
    try:
        text = manifest.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ManifestError(f"{manifest}: cannot read the manifest ({err})") from err
    is_csv = manifest.suffix.lower() == ".csv"
    entries = _csv_entries(manifest, text) if is_csv else _yaml_entries(manifest, text)
    base = manifest.parent
    items: list[BatchItem] = []
    for raw, where in entries:
        if isinstance(raw, str):
            raw = {"path": raw}
        if not isinstance(raw, dict):
            raise ManifestError(f"{where}: expected a path or a mapping with a path, got {raw!r}")
        item = _entry(raw, base, where)
        if not item.path.exists():
            raise ManifestError(f"{where}: {item.path}: no such recording")
        if item.path.is_dir() and not _is_bag_folder(item.path):
            items.extend(BatchItem(p, item.rows, where) for p in find_recordings(item.path))
        else:
            items.append(item)
    return items


def _one_input(path: Path, out: Path) -> list[BatchItem]:
    if not path.exists():
        raise BatchInputError(f"{path}: no such file or folder")
    if path.is_dir():
        if _is_bag_folder(path):
            return [BatchItem(path, {}, str(path))]
        found = find_recordings(path, skip=[out])
        if not found:
            log.warning("%s: no recordings (.mcap, .bag, ROS 2 bag folders) in this folder", path)
        return [BatchItem(p, {}, str(path)) for p in found]
    suffix = path.suffix.lower()
    if suffix in MANIFEST_SUFFIXES:
        return read_manifest(path)
    if suffix in RECORDING_SUFFIXES:
        return [BatchItem(path, {}, str(path))]
    raise BatchInputError(
        f"{path}: not a recording (.mcap, .bag, a ROS 2 bag folder), a folder of them or a manifest "
        "(.csv, .yaml)"
    )


def gather_inputs(inputs: Iterable[Path], out: Path) -> list[BatchItem]:
    """Every recording the inputs name, each once (the first naming wins), in the order given.

    Args:
        inputs: Recordings, folders and manifests.
        out: The batch's output folder (never searched).

    Raises:
        BatchInputError: An input is missing or of no known kind, or none names a recording.
        ManifestError: A manifest is malformed.
    """
    seen: dict[Path, BatchItem] = {}
    for path in inputs:
        for item in _one_input(Path(path), Path(out)):
            key = item.path.resolve()
            if key in seen:
                if item.rows and item.rows != seen[key].rows:
                    log.warning(
                        "%s: %s named again with other row options; the first stays", item.source, key
                    )
                continue
            seen[key] = item
    if not seen:
        raise BatchInputError("no recordings found in the inputs (.mcap, .bag, ROS 2 bag folders, manifests)")
    return list(seen.values())
