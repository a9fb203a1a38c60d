"""``agrisort-logs convert``: recordings between ROS 1 and 2, footage into recordings, tracks out of them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from agrisort_logs.errors import UsageError

__all__ = ["register", "run"]

_TARGETS = ("mcap", "ros2-mcap", "ros2-db3", "ros1", "mot", "mot-gt", "mp4")  # converters.convert.TARGETS

_DESCRIPTION = """\
Convert SRC into OUT; what each is comes from its name (or --to):

  recording (.bag, .mcap, bag folder) -> .mcap | .bag | FOLDER (ROS 2 bag; --to ros2-db3: SQLite)
      types, log times and messages kept; ROS 1 Header.seq is dropped going to ROS 2, 0 coming back
  video (.mp4 .mov .mkv ...)          -> .mcap | .bag | FOLDER   frames stamped with the video's own times
  folder of images                    -> .mcap | .bag | FOLDER   1/--fps apart, in natural name order
  MOT sequence (seqinfo.ini, img1/)   -> .mcap | .bag | FOLDER   with det/det.txt as a detections topic
  processed folder, annotated.mcap,
    tracks.parquet                    -> NAME.txt                MOT results, for `eval --results`
  CVAT "MOT 1.1" export (.zip)        -> FOLDER                  MOT ground truth, for `eval --gt FOLDER`
  processed folder (or a recording
    with --tracks tracks.parquet)     -> .mp4                    the tracks drawn; --frame N --png P: one
                                                                 frame as a picture
"""


def register(sub: Any) -> None:
    """Add the ``convert`` subcommand to ``sub`` (argparse's subparsers)."""
    c = sub.add_parser(
        "convert",
        usage="%(prog)s SRC [OUT] [options]",
        help="convert recordings (ROS 1 <-> ROS 2), footage into recordings, tracks into MOT files or an MP4",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        examples=[
            "agrisort-logs convert field.bag field.mcap                  # ROS 1 bag -> MCAP",
            "agrisort-logs convert out/field/field tracks.mp4            # the tracks drawn, H.264",
            "agrisort-logs convert cvat_export.zip gt/Row1               # CVAT labels -> MOT ground truth",
        ],
    )
    c.add_argument("src", type=Path, metavar="SRC", help="the input (only ever read)")
    c.add_argument(
        "out", type=Path, nargs="?", metavar="OUT", help="the output (written whole or not at all)"
    )
    c.add_argument("--to", choices=_TARGETS, help="what to make, when OUT's name does not say")
    c.add_argument("--json", action="store_true", help="print what was written as JSON")
    rec = c.add_argument_group("recordings and footage")
    rec.add_argument(
        "--compression", metavar="C", help="zstd, lz4 or none (mcap); zstd (ROS 2 bags); bz2, lz4"
    )
    rec.add_argument(
        "--exclude-topic", action="append", default=[], metavar="TOPIC", help="leave a topic out (repeatable)"
    )
    rec.add_argument("--fps", type=float, help="an image folder's frame rate (default 10); the MP4's")
    rec.add_argument(
        "--image", metavar="KIND", help="image kind written: jpeg (default), png, rgb8, bgr8, mono8"
    )
    rec.add_argument(
        "--detections",
        type=Path,
        metavar="DET.txt",
        help="MOT detections of a video's or image folder's frames",
    )
    rec.add_argument(
        "--image-topic", metavar="TOPIC", help="the image topic written; the camera read (tracks)"
    )
    rec.add_argument(
        "--max-frames", type=int, metavar="N", help="only the first N frames of a video or sequence"
    )
    vid = c.add_argument_group("tracks drawn (MP4, PNG)")
    vid.add_argument("--tracks", type=Path, metavar="PARQUET", help="tracks.parquet to draw on SRC's frames")
    vid.add_argument("--width", type=int, metavar="PX", help="scale the frames to this width")
    vid.add_argument(
        "--frame", type=int, metavar="N", help="the frame (0-based frame_index) saved with --png"
    )
    vid.add_argument(
        "--png", type=Path, metavar="PATH", help="save frame N there as a PNG (a JPEG if PATH ends in .jpg)"
    )
    c.add_argument("--label", metavar="NAME", help="CVAT: keep only the boxes of this label")
    c.set_defaults(run=run)


def _options(args: argparse.Namespace) -> Any:
    from converters.convert import ConvertOptions

    if (args.frame is None) != (args.png is None):
        raise UsageError("--frame and --png go together: --frame N --png PATH")
    if args.frame is not None and args.frame < 0:
        raise UsageError(f"--frame must be >= 0, got {args.frame}")
    if args.fps is not None and not 0.01 <= args.fps <= 10_000:
        raise UsageError(f"--fps must be between 0.01 and 10000, got {args.fps:g}")
    if args.max_frames is not None and args.max_frames < 1:
        raise UsageError(f"--max-frames must be >= 1, got {args.max_frames}")
    compression = args.compression
    if compression is not None and compression.lower() == "none":
        compression = ""
    return ConvertOptions(
        fps=args.fps,
        image=args.image,
        detections=args.detections,
        image_topic=args.image_topic,
        compression=compression,
        exclude_topics=tuple(args.exclude_topic),
        max_frames=args.max_frames,
        tracks=args.tracks,
        width=args.width,
        frame=args.frame,
        png=args.png,
        label=args.label,
    )


def _summary(result: Any) -> str:
    d = result.details
    made = {
        "mot": f"{d.get('rows', 0)} rows of MOT results",
        "mot-gt": f"ground truth: {d.get('rows')} boxes of {d.get('tracks')} tracks"
        + (f" ({d['untracked']} boxes without a track left out)" if d.get("untracked") else ""),
        "mp4": (
            f"{d.get('frames')} frames {d.get('width')}x{d.get('height')} at {d.get('fps', 0):.3g} fps"
            if d.get("video")
            else "one frame"
        )
        + (f" (frame {result.details.get('png')})" if d.get("png") and d.get("video") else ""),
    }.get(result.target)
    if made is None:
        n = d.get("messages", d.get("frames"))
        made = f"a {result.target} recording ({n} {'messages' if 'messages' in d else 'frames'})"
    written = result.output if result.output is not None else d.get("png")
    where = f": {written}" if written is not None else ""
    return f"{result.source} -> {made}{where}"


def run(args: argparse.Namespace) -> int:
    """Convert SRC into OUT and print what was written (one line, or JSON)."""
    from converters.convert import convert

    result = convert(args.src, args.out, to=args.to, options=_options(args))
    if args.json:
        payload = {
            "source": result.source,
            "target": result.target,
            "output": None if result.output is None else str(result.output),
            **result.details,
        }
        print(json.dumps(payload, indent=2, default=str))
    else:
        print(_summary(result))
    return 0
