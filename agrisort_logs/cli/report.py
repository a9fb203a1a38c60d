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


def run(args: argparse.Namespace) -> int:
    """Execute the notebook on OUT; write the page (and the figures and notebook asked for)."""
    from agrisort_logs.report.notebook import FIGURE_FILES, require_extra, run_notebook, write_notebook

    require_extra()
    if args.html.is_dir():
        raise UsageError(f"--html {args.html}: is a folder; give the page's file name (report.html)")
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
