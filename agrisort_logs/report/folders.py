"""Which processed folders a report covers, and where the demo leaves its own.

``agrisort-logs process REC --out OUT`` writes each recording into ``OUT/<name>/``; a report is on one such
folder or on a folder of them. The notebook and :func:`agrisort_logs.report.notebook.run_notebook` both
resolve their ``OUT`` here, so they agree on what is a processed folder and word the same errors.
"""

from __future__ import annotations

from pathlib import Path

from agrisort_logs.report.errors import ProcessedFolderError

__all__ = [
    "BUNCHES_FILE",
    "DEMO_OUT",
    "DEMO_PROCESSED",
    "SUMMARY_FILE",
    "TRACKS_FILE",
    "YIELD_FILE",
    "find_demo",
    "processed_folders",
]

TRACKS_FILE = "tracks.parquet"
"""A processed folder's tracks table (one row per box per frame)."""
BUNCHES_FILE = "bunches.parquet"
"""A processed folder's bunches table (one row per counted bunch)."""
YIELD_FILE = "yield.parquet"
"""A processed folder's yield table (bunches per row)."""
SUMMARY_FILE = "summary.json"
"""A processed folder's run summary."""
DEMO_OUT = Path("out/demo")
"""``agrisort-logs demo``'s default ``--out``, relative to the folder it is run from."""
DEMO_PROCESSED = DEMO_OUT / "processed"
"""Where the demo's processed recording folders are, under :data:`DEMO_OUT`."""

_MARKERS = (TRACKS_FILE, SUMMARY_FILE)  # a folder with one of these was processed
_NEEDED = (TRACKS_FILE, BUNCHES_FILE)  # what the report reads from each processed folder


def find_demo(start: Path | None = None) -> Path | None:
    """The demo's processed folder (:data:`DEMO_PROCESSED`) in ``start`` or the nearest folder above it.

    Args:
        start: Where to look first; None is the current folder.

    Returns:
        The folder, or None when ``agrisort-logs demo`` was not run there (nor in a folder above).
    """
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / DEMO_PROCESSED).is_dir():
            return folder / DEMO_PROCESSED
    return None


def _processed(folder: Path) -> bool:
    return any((folder / name).is_file() for name in _MARKERS)


def _complete(folder: Path) -> Path:
    """``folder`` when it holds every table the report reads; else a ProcessedFolderError naming it."""
    missing = [name for name in _NEEDED if not (folder / name).is_file()]
    if missing:
        raise ProcessedFolderError(
            f"{folder}: processed, but {' and '.join(missing)} missing; process the recording again with "
            "this version (agrisort-logs process)"
        )
    return folder


def processed_folders(out: Path) -> list[Path]:
    """The processed recording folders of ``out``: itself, or its processed sub-folders (sorted by name).

    Args:
        out: A processed recording's folder (``agrisort-logs process --out OUT`` writes ``OUT/<name>/``),
            or a folder of them (searched one level down).

    Returns:
        The folders, each with a ``tracks.parquet`` and a ``bunches.parquet``.

    Raises:
        ProcessedFolderError: ``out`` is missing or not a folder, holds no processed folder, or a processed
            folder lacks a table the report reads (the message names the folder).
    """
    if not out.exists():
        raise ProcessedFolderError(
            f"{out}: no such folder; give a processed recording's folder (agrisort-logs process REC --out "
            "OUT writes OUT/<name>/) or a folder of them"
        )
    if not out.is_dir():
        raise ProcessedFolderError(
            f"{out}: not a folder; give a processed recording's folder or a folder of them"
        )
    if _processed(out):
        return [_complete(out)]
    try:
        subs = sorted(d for d in out.iterdir() if d.is_dir() and not d.name.startswith("."))
    except OSError as err:
        raise ProcessedFolderError(f"{out}: cannot list the folder ({err.strerror})") from err
    found = [_complete(d) for d in subs if _processed(d)]
    if not found:
        raise ProcessedFolderError(
            f"{out}: not processed: no {TRACKS_FILE} here or in its sub-folders; process the recordings "
            "first (agrisort-logs process REC --out FOLDER)"
        )
    return found
