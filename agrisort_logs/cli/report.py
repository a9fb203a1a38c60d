"""``agrisort-logs report``: the yield report notebook, run on processed recordings, as one HTML page."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.errors import UsageError

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``report`` subcommand to ``sub`` (argparse's subparsers)."""
    r = sub.add_parser(
        "report",
        help="draw the yield report of processed recordings (bunches per row, sizes, tracks) as an HTML page",
        description="Run the yield report notebook on processed recordings and write it as one "
        "self-contained HTML page. Needs the notebook extra: pip install 'agrisort-logs[notebook]'.",
        examples=[
            "agrisort-logs report out/field --html report.html",
            "agrisort-logs report out/season --html season.html --figures figures",
        ],
    )
    r.add_argument(
        "out",
        type=Path,
        metavar="OUT",
        help="a processed recording's folder (agrisort-logs process --out OUT writes OUT/<name>/), or a "
        "folder of them",
    )
    r.add_argument(
        "--html",
        type=Path,
        default=Path("report.html"),
        metavar="FILE",
        help="the page to write (default: report.html)",
    )
    r.add_argument(
        "--figures", type=Path, default=None, metavar="DIR", help="also save each figure as DIR/*.png"
    )
    r.add_argument(
        "--notebook",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the executed notebook (.ipynb)",
    )
    r.add_argument(
        "--recording",
        default=None,
        metavar="NAME",
        help="the recording whose tracks the timeline draws (default: the first folder's)",
    )
    r.add_argument(
        "--json",
        action="store_true",
        help='print the files written as JSON: {"html": ..., "notebook": ..., "figures": [...]}',
    )
    r.set_defaults(run=run)


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _check_targets(args: argparse.Namespace) -> None:
    """What the report writes is neither what it reads nor written twice.

    Raises:
        UsageError: A file to write is in a processed folder, is one of OUT's tables or reports, or two
            options name the same file.
        ProcessedFolderError: OUT holds no processed folder.
    """
    from agrisort_logs.report.folders import processed_folders
    from agrisort_logs.write.outputs import OUTPUT_FILES

    folders = [f.resolve() for f in processed_folders(args.out)]
    out = args.out.resolve()
    targets = [("--html", args.html), ("--notebook", args.notebook), ("--figures", args.figures)]
    seen: dict[Path, str] = {}
    for flag, path in targets:
        if path is None:
            continue
        where = path.resolve()
        inside = next((f for f in folders if _inside(where, f)), None)
        if inside is not None:
            raise UsageError(
                f"{flag} {path}: is in the processed folder {inside}, which the report reads; "
                "write the report outside it"
            )
        if _inside(where, out) and where.name in OUTPUT_FILES | {"batch.json"}:
            raise UsageError(f"{flag} {path}: is one of the files the report reads; give another file name")
        if where in seen:
            raise UsageError(f"{flag} {path}: {seen[where]} writes the same file; give each its own")
        seen[where] = flag


def run(args: argparse.Namespace) -> int:
    """Execute the notebook on OUT; write the page (and the figures and notebook asked for)."""
    from agrisort_logs.report.notebook import FIGURE_FILES, require_extra, run_notebook, write_notebook

    require_extra()
    if args.html.is_dir():
        raise UsageError(f"--html {args.html}: is a folder; give the page's file name (report.html)")
    _check_targets(args)
    nb = run_notebook(args.out, args.html, args.figures, recording=args.recording)
    written = [args.html]
    if args.notebook is not None:
        write_notebook(nb, args.notebook)
        written.append(args.notebook)
    if args.figures is not None:
        written.append(args.figures)
    if args.json:
        figures = None
        if args.figures is not None:
            figures = [str(f) for f in (args.figures / n for n in FIGURE_FILES.values()) if f.is_file()]
        payload = {
            "html": str(args.html),
            "notebook": None if args.notebook is None else str(args.notebook),
            "figures": figures,
        }
        print(json.dumps(payload, indent=2))
    print(f"report: {', '.join(str(p) for p in written)}", file=sys.stderr)
    return 0
