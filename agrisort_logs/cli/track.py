"""``agrisort-logs track``: MOT-format sequences in, MOT results out."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agrisort_logs.cli.common import (
    EXIT_CODES_INPUTS,
    USER_ERRORS,
    config_from,
    print_error,
    show_progress,
    tracking_flags,
)
from agrisort_logs.markdown import cell as md_cell

if TYPE_CHECKING:
    from agrisort_logs.pipeline.sequence import SequenceRun

__all__ = ["register", "run"]

_HEADER = (
    "| sequence | frames | tracks | tracker frames/s | camera-motion fallbacks | skipped frames "
    "| tracks before stitching |\n|---|---|---|---|---|---|---|"
)


def register(sub: Any) -> None:
    """Add the ``track`` subcommand to ``sub`` (argparse's subparsers)."""
    t = sub.add_parser(
        "track",
        usage="%(prog)s SEQ [SEQ ...] --out OUT [options]",
        help="track MOT-format sequences (seqinfo.ini, img1/, det/det.txt)",
        description="Track each sequence into OUT/<sequence>.txt (MOT results). A sequence that fails "
        "(a malformed seqinfo.ini or det.txt) is named on stderr and writes no results; the others "
        "still run.",
        epilog=EXIT_CODES_INPUTS,
        examples=[
            "agrisort-logs track out/demo/sequences/DemoRow --out results",
            "agrisort-logs track sequences/ --out results --preset paper --cmc orb-homography",
        ],
    )
    t.add_argument(
        "sequences",
        nargs="+",
        type=Path,
        metavar="SEQ",
        help="a sequence folder, or a folder of sequence folders",
    )
    tracking_flags(t)
    t.add_argument("--out", type=Path, required=True, help="folder for <sequence>.txt results")
    t.add_argument(
        "--json",
        action="store_true",
        help='print {"results": OUT, "sequences": [...], "failed": [...]} instead of the table',
    )
    t.set_defaults(run=run)


def _row(seq_run: SequenceRun) -> dict[str, Any]:
    fps = seq_run.tracker_fps
    return {
        "name": seq_run.name,
        "frames": seq_run.frames,
        "tracks": seq_run.tracks,
        "tracker_fps": fps if math.isfinite(fps) else None,  # None: no time spent (no frames)
        "motion_failures": seq_run.motion_failures,
        "skipped_frames": len(seq_run.skipped_frames),
        "skipped_files": list(seq_run.skipped_frames),
        "tracks_before_stitching": seq_run.tracks_before_stitching,
        "results": None if seq_run.output is None else str(seq_run.output),
    }


def run(args: argparse.Namespace) -> int:
    """Track each sequence; print a table row per sequence (or one JSON document).

    Returns:
        0 when every sequence was tracked, 1 when some failed (each named on standard error).

    Raises:
        SequenceError: A path is neither a sequence nor a folder of them (before any is tracked).
    """
    from agrisort_logs.mot import find_sequences, read_sequence_info
    from agrisort_logs.pipeline.sequence import track_sequence

    config = config_from(args)
    rows: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    for path in find_sequences(args.sequences):
        try:
            info = read_sequence_info(path)
            seq_run = track_sequence(info, args.out, config, progress=show_progress(args))
        except USER_ERRORS as err:
            print_error(err if str(path) in str(err) else f"{path}: {err}")
            failed.append({"sequence": str(path), "error": " ".join(str(err).split())})
            continue
        rows.append(_row(seq_run))
        if args.json:
            continue
        if len(rows) == 1:  # only above a first row: errors alone print no empty table
            print(_HEADER)
        r = rows[-1]
        fps = "inf" if r["tracker_fps"] is None else f"{r['tracker_fps']:.1f}"
        print(
            f"| {md_cell(r['name'])} | {r['frames']} | {r['tracks']} | {fps} | {r['motion_failures']} | "
            f"{r['skipped_frames']} | {r['tracks_before_stitching']} |",
            flush=True,
        )
    if args.json:
        print(json.dumps({"results": str(args.out), "sequences": rows, "failed": failed}, indent=2))
    elif rows:
        print(f"results: {args.out}", file=sys.stderr)
    return 1 if failed else 0
