"""``agrisort-logs demo``: the main job on a built-in default row, end to end and scored."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import config_from, show_progress, tracking_flags

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``demo`` subcommand to ``sub`` (argparse's subparsers)."""
    d = sub.add_parser(
        "demo",
        help="write a synthetic field recording (ROS 2 MCAP), process it end to end and score the tracks",
        description="Render a synthetic vineyard row, record it as a ROS 2 MCAP field recording (camera, "
        "detections, depth, GNSS, row topic), process it as `process` does and score the tracks against "
        "the row's ground truth; print the steps, the scores and, last, the yield table beside the truth.",
        examples=[
            "agrisort-logs demo                               # writes out/demo/",
            "agrisort-logs demo --out /tmp/demo --json > demo.json",
        ],
    )
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    d.add_argument(
        "--json",
        action="store_true",
        help="print one JSON document (recording, outputs, yield with the truth, scores); the steps go to "
        "stderr",
    )
    tracking_flags(d)
    d.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Render, record, process and score; print the steps, the scores and the yield table (or JSON)."""
    from agrisort_logs import demo
    from agrisort_logs.pipeline.process import ProcessOptions

    opts = ProcessOptions(config=config_from(args), progress=show_progress(args))
    made = demo.demo_run(args.out, opts, sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(made.as_dict(), indent=2))
    return 0
