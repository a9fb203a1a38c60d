"""``agrisort-logs demo``: the main job on a built-in default row, end to end and scored."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import config_from, show_progress, tracking_flags

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``demo`` subcommand to ``sub`` (argparse's subparsers)."""
    d = sub.add_parser(
        "demo",
        help="write a synthetic field recording (ROS 2 MCAP), process it end to end and score the tracks",
    )
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    tracking_flags(d)
    d.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Render, record, process and score; print the steps and the scores."""
    from agrisort_logs.pipeline import demo
    from agrisort_logs.pipeline.process import ProcessOptions

    opts = ProcessOptions(config=config_from(args), progress=show_progress(args))
    report = demo.run_demo(args.out, opts, sys.stdout)
    print(report.to_markdown())
    return 0
