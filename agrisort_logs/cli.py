"""The ``agrisort-logs`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from agrisort_logs import __version__
from agrisort_logs.errors import AgrisortLogsError, UsageError
from tracker import CMC_METHODS, PRESETS, TrackerConfig, TrackerError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="agrisort-logs",
        description="Track grape bunches with AgriSORT and score the tracks.",
    )
    p.add_argument("--version", action="version", version=f"agrisort-logs {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("track", help="track MOT-format sequences (seqinfo.ini, img1/, det/det.txt)")
    t.add_argument(
        "sequences",
        nargs="+",
        type=Path,
        metavar="SEQ",
        help="a sequence folder, or a folder of sequence folders",
    )
    _tracking_flags(t)
    t.add_argument("--out", type=Path, required=True, help="folder for <sequence>.txt results")

    e = sub.add_parser("eval", help="score MOT results against ground truth with TrackEval")
    e.add_argument("--gt", type=Path, required=True, help="a sequence folder, or a folder of them, with gt")
    e.add_argument("--results", type=Path, required=True, help="folder of <sequence>.txt results")
    e.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")

    d = sub.add_parser("demo", help="render a small synthetic vineyard row, track it and score it")
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    _tracking_flags(d)
    return p


def _tracking_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=PRESETS, default="default", help="tracker preset (default: default)")
    p.add_argument(
        "--cmc", choices=CMC_METHODS, default=None, help="camera-motion method (default: lk-affine)"
    )
    p.add_argument("--min-score", type=float, default=None, metavar="S", help="ignore detections below S")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _config(args: argparse.Namespace) -> TrackerConfig:
    over: dict[str, object] = {}
    if args.cmc is not None:
        over["cmc"] = args.cmc
    if args.min_score is not None:
        if not 0.0 <= args.min_score <= 1.0:
            raise UsageError(f"--min-score must be between 0 and 1, got {args.min_score}")
        over["min_score"] = args.min_score
    return TrackerConfig.preset(args.preset, **over)


def _track(seqs: list[Path], out: Path, args: argparse.Namespace) -> None:
    from agrisort_logs.mot import find_sequences, read_sequence_info
    from agrisort_logs.pipeline import track_sequence

    config = _config(args)
    infos = [read_sequence_info(s) for s in find_sequences(seqs)]
    print("| sequence | frames | tracks | tracker frames/s | camera-motion fallbacks | skipped frames |")
    print("|---|---|---|---|---|---|")
    for info in infos:
        run = track_sequence(info, out, config, progress=not args.no_progress and sys.stderr.isatty())
        print(
            f"| {run.name} | {run.frames} | {run.tracks} | {run.tracker_fps:.1f} | "
            f"{run.motion_failures} | {len(run.skipped_frames)} |",
            flush=True,
        )
    print(f"results: {out}")


def _eval(gt: Path, results: Path, as_json: bool) -> None:
    from agrisort_logs.evaluate import evaluate

    report = evaluate(gt, results)
    print(report.to_json() if as_json else report.to_markdown())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 on bad input)."""
    logging.basicConfig(level=logging.WARNING, format="agrisort-logs: warning: %(message)s")
    args = _parser().parse_args(argv)
    try:
        if args.command == "track":
            _track(args.sequences, args.out, args)
        elif args.command == "eval":
            _eval(args.gt, args.results, args.json)
        else:
            from agrisort_logs.demo import render_demo

            seq = render_demo(args.out / "sequences")
            print(f"demo sequence: {seq}")
            _track([seq], args.out / "results", args)
            _eval(seq, args.out / "results", False)
    except (AgrisortLogsError, TrackerError) as err:
        print(f"agrisort-logs: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
