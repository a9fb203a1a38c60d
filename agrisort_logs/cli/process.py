"""``agrisort-logs process``: recordings in; annotated recordings, Parquet tables and summaries out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import (
    USER_ERRORS,
    config_from,
    pairs,
    print_error,
    show_progress,
    tracking_flags,
)
from agrisort_logs.errors import UsageError

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``process`` subcommand to ``sub`` (argparse's subparsers)."""
    r = sub.add_parser(
        "process",
        help="track the cameras of recordings (MCAP, ROS 2 bag, ROS 1 bag); write annotated copies, tables",
    )
    r.add_argument(
        "recordings", nargs="+", type=Path, metavar="RECORDING", help=".mcap file, ROS 2 bag folder or .bag"
    )
    r.add_argument("--out", type=Path, required=True, help="output folder; each recording gets OUT/<name>/")
    r.add_argument(
        "--image-topic",
        action="append",
        default=[],
        metavar="TOPIC",
        help="camera topic to process (repeatable; default: the recording's only colour image topic)",
    )
    r.add_argument(
        "--detections-topic",
        action="append",
        default=[],
        metavar="[IMAGE_TOPIC=]TOPIC",
        help="vision_msgs/Detection2DArray topic (IMAGE_TOPIC=TOPIC per camera when there are several)",
    )
    r.add_argument(
        "--detections",
        action="append",
        default=[],
        type=str,
        metavar="[IMAGE_TOPIC=]FILE",
        help="MOT det.txt with the detections, frames numbered in image order from 1",
    )
    r.add_argument("--json", action="store_true", help="print each run's summary as JSON")
    tracking_flags(r)
    r.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Process each recording; a failed one is reported and the others still run (exit code 2)."""
    from agrisort_logs.pipeline.process import ProcessOptions, process_recording

    opts = ProcessOptions(
        image_topics=list(dict.fromkeys(args.image_topic)),
        detections_topics=pairs(args.detections_topic, "--detections-topic"),
        detections_files={k: Path(v) for k, v in pairs(args.detections, "--detections").items()},
        config=config_from(args),
        progress=show_progress(args),
    )
    for key, path in opts.detections_files.items():
        if not path.is_file():
            raise UsageError(f"--detections {path}: no such file")
        if key in opts.detections_topics:
            raise UsageError(f"both --detections and --detections-topic given for {key or 'the camera'}")
    failed = 0
    if not args.json:
        print("| recording | camera | frames | decoded | skipped | tracks | frames/s | truncated |")
        print("|---|---|---|---|---|---|---|---|")
    for rec in args.recordings:
        try:
            summary = process_recording(rec, args.out, opts)
        except USER_ERRORS as err:
            print_error(err)
            failed += 1
            continue
        if args.json:
            print(summary.to_json(), flush=True)
            continue
        for cam in summary.cameras:
            print(
                f"| {Path(summary.recording).name} | {cam.image_topic} | {cam.frames_read} | "
                f"{cam.frames_decoded} | "
                f"{cam.frames_skipped} | {cam.tracks} | {summary.timings_s.get('frames_per_s', 0):.1f} | "
                f"{'yes' if summary.truncated else 'no'} |",
                flush=True,
            )
        print(f"outputs: {Path(summary.outputs['summary']).parent}", file=sys.stderr)
    return 2 if failed else 0
