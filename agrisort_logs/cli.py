"""The ``agrisort-logs`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from agrisort_logs import __version__
from agrisort_logs.errors import AgrisortLogsError, UsageError
from tracker import CMC_METHODS, PRESETS, TrackerConfig, TrackerError

__all__ = ["main"]


def _one_line(err: BaseException | str) -> str:
    return " ".join(str(err).split())


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other error of the tool."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"agrisort-logs: error: {_one_line(message)} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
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
    _tracking_flags(r)

    i = sub.add_parser("inspect", help="list a recording's topics, counts, time range and candidate topics")
    i.add_argument("recording", type=Path, metavar="RECORDING")
    i.add_argument("--json", action="store_true", help="print JSON")

    d = sub.add_parser(
        "demo",
        help="write a synthetic field recording (ROS 2 MCAP), process it end to end and score the tracks",
    )
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    _tracking_flags(d)
    return p


def _pairs(values: list[str], flag: str) -> dict[str, str]:
    """``[IMAGE_TOPIC=]VALUE`` flags as {image topic or "": value}."""
    out: dict[str, str] = {}
    for v in values:
        key, sep, value = v.partition("=")
        if not sep:
            key, value = "", v
        if not value or (sep and not key):
            raise UsageError(f"{flag} {v!r}: expected [IMAGE_TOPIC=]VALUE")
        if key in out:
            raise UsageError(f"{flag} given twice for {key or 'the camera'}")
        out[key] = value
    return out


def _process(args: argparse.Namespace) -> int:
    from agrisort_logs.process import ProcessOptions, process_recording

    opts = ProcessOptions(
        image_topics=list(dict.fromkeys(args.image_topic)),
        detections_topics=_pairs(args.detections_topic, "--detections-topic"),
        detections_files={k: Path(v) for k, v in _pairs(args.detections, "--detections").items()},
        config=_config(args),
        progress=not args.no_progress and sys.stderr.isatty(),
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
        except (AgrisortLogsError, TrackerError) as err:
            print(f"agrisort-logs: error: {_one_line(err)}", file=sys.stderr)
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


def _demo(args: argparse.Namespace) -> None:
    from agrisort_logs.demo import render_demo
    from agrisort_logs.process import ProcessOptions, process_recording
    from converters.recording import sequence_to_recording
    from converters.tables import tracks_to_mot

    seq = render_demo(args.out / "sequences")
    recording = sequence_to_recording(
        seq, args.out / "recordings" / "demo_row.mcap", detections_latency_ns=20_000_000
    )
    print(
        f"demo recording: {recording.path} ({recording.frames} frames {recording.width}x{recording.height}, "
        f"topics {recording.image_topic} and {recording.detections_topic})"
    )
    opts = ProcessOptions(config=_config(args), progress=not args.no_progress and sys.stderr.isatty())
    summary = process_recording(recording.path, args.out / "processed", opts)
    cam = summary.cameras[0]
    print(
        f"processed: {cam.frames_decoded} frames, {cam.tracks} tracks, "
        f"{summary.timings_s['frames_per_s']:.1f} frames/s end to end"
    )
    for name, path in summary.outputs.items():
        print(f"  {name}: {path}")
    results = args.out / "results"
    tracks_to_mot(Path(summary.outputs["tracks"]), results / f"{seq.name}.txt")
    _eval(seq, results, False)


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
        elif args.command == "process":
            return _process(args)
        elif args.command == "inspect":
            from agrisort_logs.inspection import inspect_recording

            report = inspect_recording(args.recording)
            print(report.to_json() if args.json else report.to_text())
        else:
            _demo(args)
    except (AgrisortLogsError, TrackerError) as err:
        print(f"agrisort-logs: error: {_one_line(err)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
