"""``agrisort-logs eval``: MOT results scored against ground truth with TrackEval."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``eval`` subcommand to ``sub`` (argparse's subparsers)."""
    e = sub.add_parser(
        "eval",
        help="score MOT results against ground truth with TrackEval",
        description="Score MOT results (RESULTS/<sequence>.txt) against the ground truth of each sequence "
        "(<sequence>/gt/gt.txt) with TrackEval: MOTA, IDF1, HOTA, FP, FN, IDs, MT, ML per sequence and "
        "combined.",
        examples=[
            "agrisort-logs eval --gt gt --results results",
            "agrisort-logs eval --gt out/demo/sequences --results results --json",
        ],
    )
    e.add_argument("--gt", type=Path, required=True, help="a sequence folder, or a folder of them, with gt")
    e.add_argument("--results", type=Path, required=True, help="folder of <sequence>.txt results")
    e.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")
    e.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the scores as a markdown table (or JSON)."""
    from agrisort_logs.evaluate import evaluate

    report = evaluate(args.gt, args.results)
    print(report.to_json() if args.json else report.to_markdown())
    return 0
