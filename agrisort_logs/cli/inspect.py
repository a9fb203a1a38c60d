"""``agrisort-logs inspect``: what a recording holds, before processing it."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``inspect`` subcommand to ``sub`` (argparse's subparsers)."""
    i = sub.add_parser(
        "inspect",
        help="list a recording's topics, counts, time range and candidate topics",
        description="List a recording's topics with their types and message counts, its time range, and "
        "the topics `process` would take as camera, detections, depth, GNSS and row (the recording is only "
        "read).",
        examples=[
            "agrisort-logs inspect field.mcap",
            "agrisort-logs inspect rosbag2_2024_09_12/ --json     # a ROS 2 bag folder, as JSON",
        ],
    )
    i.add_argument("recording", type=Path, metavar="RECORDING")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the report as text (or JSON)."""
    from agrisort_logs.recording.inspection import inspect_recording

    report = inspect_recording(args.recording)
    print(report.to_json() if args.json else report.to_text())
    return 0
