"""``agrisort-logs batch``: many recordings, on a local process pool or a Ray cluster, resumably."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agrisort_logs.cli.common import (
    EXIT_CODES_INPUTS,
    config_from,
    model_flags,
    model_from,
    pairs,
    print_error,
    row_flags,
    rows_from,
    tracking_flags,
)
from agrisort_logs.errors import UsageError
from agrisort_logs.markdown import cell as md_cell

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``batch`` subcommand to ``sub`` (argparse's subparsers)."""
    b = sub.add_parser(
        "batch",
        usage="%(prog)s INPUT [INPUT ...] --out OUT [options]",
        help="process many recordings (resumable), on a local process pool or a Ray cluster; merged tables",
        description="Process every recording of the inputs into OUT/<name>/ as `process` does, skipping "
        "those whose outputs are current (same recording, same settings); then write the merged "
        "OUT/bunches.parquet and OUT/yield.parquet and OUT/batch.json. A recording that fails is named on "
        "stderr and in batch.json (its error) and leaves no outputs; the others still run.",
        epilog=EXIT_CODES_INPUTS,
        examples=[
            "agrisort-logs batch recordings/ --out out/season --workers 2",
            "agrisort-logs batch manifest.yaml --out out/season     # rows and topics per recording",
            "agrisort-logs batch recordings/ --out out/season --engine ray --address head:6379",
        ],
    )
    b.add_argument(
        "inputs",
        nargs="+",
        type=Path,
        metavar="INPUT",
        help="a recording (.mcap, .bag, ROS 2 bag folder), a folder searched for them, or a manifest "
        "(.csv or .yaml: path and optional row_id, rows, row_topic, gnss_topic, row_map, camera_side, "
        "depth_topic per recording; relative paths are relative to the manifest)",
    )
    b.add_argument("--out", type=Path, required=True, help="output folder: OUT/<name>/ per recording")
    b.add_argument(
        "--engine", default="local", metavar="ENGINE", help="local (a process pool, the default) or ray"
    )
    b.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="recordings at once (default: this machine's CPUs; with --address, the cluster's CPUs)",
    )
    b.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="join this running Ray cluster (its head's HOST:PORT, as `ray start --head` prints it) instead "
        "of starting a local one; every node needs agrisort-logs and the inputs and --out at the same paths",
    )
    b.add_argument(
        "--retries",
        type=int,
        default=2,
        metavar="N",
        help="run a recording again up to N times when its worker dies (killed, out of memory); "
        "errors such as a corrupt recording are not retried (default: 2)",
    )
    b.add_argument("--force", action="store_true", help="process every recording again, even current ones")
    b.add_argument("--json", action="store_true", help="print batch.json instead of a markdown table")
    b.add_argument(
        "--image-topic",
        action="append",
        default=[],
        metavar="TOPIC",
        help="camera topic to process in every recording (repeatable; default: each one's only colour "
        "image topic)",
    )
    b.add_argument(
        "--detections-topic",
        action="append",
        default=[],
        metavar="[IMAGE_TOPIC=]TOPIC",
        help="vision_msgs/Detection2DArray topic (IMAGE_TOPIC=TOPIC per camera when there are several)",
    )
    b.add_argument(
        "--pair-tolerance-ms",
        type=float,
        default=None,
        metavar="MS",
        help="largest difference between an image's header stamp and its detections' (default: 1 ms)",
    )
    tracking_flags(b)
    row_flags(b)
    model_flags(b)  # with --device cuda, each Ray task asks for one GPU
    b.set_defaults(run=run)


def _check(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.retries < 0:
        raise UsageError(f"--retries must be 0 or more, got {args.retries}")
    if args.address and args.engine != "ray":
        raise UsageError("--address is for --engine ray")
    if args.pair_tolerance_ms is not None and not 0 <= args.pair_tolerance_ms <= 1000:
        raise UsageError(f"--pair-tolerance-ms must be between 0 and 1000, got {args.pair_tolerance_ms}")


def _table(entries: list[dict[str, Any]]) -> str:
    lines = [
        "| recording | status | frames | bunches | s | frames/s | attempts | error |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        t = e["timings_s"]
        error = md_cell(e["error"] or "")
        lines.append(
            f"| {md_cell(e['name'])} | {e['status']} | {e['frames']} | {e['bunches']} | "
            f"{t.get('task', 0):.1f} | {t.get('frames_per_s', 0):.1f} | {e['attempts']} | {error} |"
        )
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """Run the batch; 0 when every recording is done, 1 when some failed."""
    from agrisort_logs.batch import BatchOptions, EngineSettings, engine_available, gather_inputs, run_batch
    from agrisort_logs.batch.progress import progress_mode
    from agrisort_logs.pipeline.process import ProcessOptions

    _check(args)
    engine_available(args.engine)  # before anything is read or written
    opts = BatchOptions(
        out=args.out,
        engine=args.engine,
        engine_settings=EngineSettings(workers=args.workers, retries=args.retries, address=args.address),
        force=args.force,
        progress=progress_mode(not args.no_progress),
    )
    process = ProcessOptions(
        image_topics=list(dict.fromkeys(args.image_topic)),
        detections_topics=pairs(args.detections_topic, "--detections-topic"),
        config=config_from(args),
        rows=rows_from(args),
        model=model_from(args),
    )
    if args.pair_tolerance_ms is not None:
        process.pair_tolerance_s = args.pair_tolerance_ms / 1000
    items = gather_inputs(args.inputs, args.out)
    report = run_batch(items, process, opts)
    if args.json:
        sys.stdout.write(report.to_json() + "\n")
    else:
        sys.stdout.write(_table(list(report.entries.values())))
    for e in report.entries.values():
        if e["status"] == "failed":
            error = " ".join(str(e["error"] or "failed").split())
            print_error(error if e["recording"] in error else f"{e['recording']}: {error}")
    totals = report.totals()
    print(
        f"batch: {totals['done']} done, {totals['skipped']} skipped, {totals['failed']} failed; "
        f"outputs: {args.out / 'batch.json'}, {args.out / 'bunches.parquet'}, {args.out / 'yield.parquet'}",
        file=sys.stderr,
    )
    return 1 if totals["failed"] else 0
