"""``agrisort-logs track``: MOT-format sequences in, MOT results out."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import config_from, show_progress, tracking_flags

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``track`` subcommand to ``sub`` (argparse's subparsers)."""
    t = sub.add_parser("track", help="track MOT-format sequences (seqinfo.ini, img1/, det/det.txt)")
    t.add_argument(
        "sequences",
        nargs="+",
        type=Path,
        metavar="SEQ",
        help="a sequence folder, or a folder of sequence folders",
    )
    tracking_flags(t)
    t.add_argument("--out", type=Path, required=True, help="folder for <sequence>.txt results")
    t.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Track each sequence, print a table row per sequence."""
    from agrisort_logs.mot import find_sequences, read_sequence_info
    from agrisort_logs.pipeline.sequence import track_sequence

    config = config_from(args)
    infos = [read_sequence_info(s) for s in find_sequences(args.sequences)]
    print(
        "| sequence | frames | tracks | tracker frames/s | camera-motion fallbacks | skipped frames "
        "| tracks before stitching |"
    )
    print("|---|---|---|---|---|---|---|")
    for info in infos:
        seq_run = track_sequence(info, args.out, config, progress=show_progress(args))
        print(
            f"| {seq_run.name} | {seq_run.frames} | {seq_run.tracks} | {seq_run.tracker_fps:.1f} | "
            f"{seq_run.motion_failures} | {len(seq_run.skipped_frames)} | "
            f"{seq_run.tracks_before_stitching} |",
            flush=True,
        )
    print(f"results: {args.out}")
    return 0
