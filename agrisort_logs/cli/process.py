"""``agrisort-logs process``: recordings in; annotated recordings, Parquet tables and summaries out."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import (
    EXIT_CODES_INPUTS,
    USER_ERRORS,
    config_from,
    model_flags,
    model_from,
    pairs,
    print_error,
    row_flags,
    rows_from,
    show_progress,
    tracking_flags,
)
from agrisort_logs.errors import OutputConflictError, UsageError
from agrisort_logs.markdown import cell as md_cell

__all__ = ["register"]

log = logging.getLogger(__name__)


def register(sub: Any) -> None:
    """Add the ``process`` subcommand to ``sub`` (argparse's subparsers)."""
    r = sub.add_parser(
        "process",
        usage="%(prog)s RECORDING [RECORDING ...] --out OUT [options]",
        help="track the cameras of recordings (MCAP, ROS 2 bag, ROS 1 bag); write annotated copies, tables",
        description="Track the cameras of each recording into OUT/<name>/: an annotated copy, Parquet tables "
        "and summary.json. A recording that fails (corrupt, no such topic ...) is named on stderr and "
        "leaves no outputs; the others still run.",
        epilog=EXIT_CODES_INPUTS,
        examples=[
            "agrisort-logs process field.mcap --out out/field                  # detections the robot logged",
            "agrisort-logs process field.mcap --out out/field --model best.onnx  # or your YOLO export's",
            "agrisort-logs process field.mcap --out out/field --gnss-topic /gnss/fix --row-map rows.geojson",
        ],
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
    r.add_argument(
        "--pair-tolerance-ms",
        type=float,
        default=None,
        metavar="MS",
        help="largest difference between an image's header stamp and its detections' (default: 1 ms)",
    )
    r.add_argument(
        "--replace",
        action="store_true",
        help="replace OUT/<name>/ where it holds the outputs of another recording of the same name "
        "(without it such a recording fails and those outputs are kept; a re-run of the same recording "
        "always replaces its own)",
    )
    r.add_argument(
        "--json",
        action="store_true",
        help="print each recording's summary.json instead of the table: one JSON object per line "
        "(JSON lines)",
    )
    tracking_flags(r)
    row_flags(r)
    model_flags(r)
    r.set_defaults(run=run)


def _distinct(paths: list[Path]) -> list[Path]:
    """The recordings given, each once (the same file named twice is processed once, with a warning)."""
    seen: dict[Path, Path] = {}
    for p in paths:
        key = p.resolve()
        if key in seen:
            log.warning("%s: given twice (as %s too); processed once", p, seen[key])
            continue
        seen[key] = p
    return list(seen.values())


def run(args: argparse.Namespace) -> int:
    """Process each recording; a failed one is reported and the others still run.

    Returns:
        0 when every recording was processed, 1 when some failed (each named on standard error).

    Raises:
        UsageError: A flag is wrong or a recording is missing (before any is processed).
    """
    from agrisort_logs.pipeline.naming import output_names, outputs_of_another
    from agrisort_logs.pipeline.process import ProcessOptions, process_recording

    if args.pair_tolerance_ms is not None and not 0 <= args.pair_tolerance_ms <= 1000:
        raise UsageError(f"--pair-tolerance-ms must be between 0 and 1000, got {args.pair_tolerance_ms}")
    opts = ProcessOptions(
        image_topics=list(dict.fromkeys(args.image_topic)),
        detections_topics=pairs(args.detections_topic, "--detections-topic"),
        detections_files={k: Path(v) for k, v in pairs(args.detections, "--detections").items()},
        config=config_from(args),
        progress=show_progress(args),
        rows=rows_from(args),
        model=model_from(args),
    )
    if args.pair_tolerance_ms is not None:
        opts.pair_tolerance_s = args.pair_tolerance_ms / 1000
    for key, path in opts.detections_files.items():
        if not path.is_file():
            raise UsageError(f"--detections {path}: no such file")
        if key in opts.detections_topics:
            raise UsageError(f"both --detections and --detections-topic given for {key or 'the camera'}")
    recordings = _distinct(args.recordings)
    missing = [rec for rec in recordings if not rec.exists()]
    if missing:  # a typo: said before hours of processing, and nothing is done
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise UsageError(
            f"{missing[0]}: no such file or folder{more}; give an .mcap file, a ROS 2 bag folder or a .bag"
        )
    failed = 0
    header = not args.json
    for rec, (name, reason) in zip(recordings, output_names(recordings), strict=True):
        if reason:
            log.warning("%s: %s", rec, reason)
        try:
            other = "" if args.replace else outputs_of_another(args.out / name, rec)
            if other:
                raise OutputConflictError(
                    f"{rec}: {args.out / name} holds the outputs of another recording, {other}; they were "
                    "kept: give another --out, or --replace to replace them"
                )
            summary = process_recording(rec, args.out, opts, name=name, name_reason=reason)
        except USER_ERRORS as err:
            print_error(err if str(rec) in str(err) else f"{rec}: {err}")
            failed += 1
            continue
        if args.json:
            print(summary.to_json(indent=None), flush=True)
            continue
        if header:  # only above a first row: errors alone print no empty table
            print(
                "| recording | camera | frames | decoded | skipped | tracks | bunches | frames/s "
                "| truncated |"
            )
            print("|---|---|---|---|---|---|---|---|---|")
            header = False
        for cam in summary.cameras:
            print(
                f"| {md_cell(Path(summary.recording).name or Path(summary.recording).resolve().name)} | "
                f"{md_cell(cam.image_topic)} | {cam.frames_read} | "
                f"{cam.frames_decoded} | "
                f"{cam.frames_skipped} | {cam.tracks} | {summary.bunches} | "
                f"{summary.timings_s.get('frames_per_s', 0):.1f} | "
                f"{'yes' if summary.truncated else 'no'} |",
                flush=True,
            )
        print(f"outputs: {Path(summary.outputs['summary']).parent}", file=sys.stderr)
    return 1 if failed else 0
