"""What the subcommands share: one-line errors, the tracking flags, the parser class."""

from __future__ import annotations

import argparse
import sys
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from agrisort_logs.errors import AgrisortLogsError, UsageError
from tracker import CMC_METHODS, PRESETS, TrackerConfig, TrackerError

if TYPE_CHECKING:
    from agrisort_logs.detect import ModelOptions
    from agrisort_logs.pipeline.sensors import RowOptions

__all__ = [
    "EXIT_CODES",
    "EXIT_CODES_INPUTS",
    "EXIT_CODES_MAIN",
    "USER_ERRORS",
    "Command",
    "HelpFormatter",
    "Parser",
    "config_from",
    "model_flags",
    "model_from",
    "one_line",
    "pairs",
    "print_error",
    "row_flags",
    "rows_from",
    "show_progress",
    "tracking_flags",
]

USER_ERRORS: tuple[type[Exception], ...] = (AgrisortLogsError, TrackerError)
"""The error roots the command line reports as one line with exit code 2 (converters' errors included)."""

_STOPPED = (
    "2 usage or input error (the command stopped; one line on stderr says why), 130 Ctrl-C, 143 SIGTERM"
)
EXIT_CODES = f"exit codes: 0 done, {_STOPPED}"
"""The ``--help`` epilog of a command of one input (the default of :class:`Parser`)."""
EXIT_CODES_INPUTS = (
    "exit codes: 0 every input done, 1 some inputs failed (one line on stderr each, naming it; the others "
    f"were done), {_STOPPED}"
)
"""The ``--help`` epilog of a command that goes on past a failed input (process, batch, track)."""
EXIT_CODES_MAIN = (
    "exit codes: 0 done (and agrisort-logs alone, which prints this help), 1 some inputs failed (process, "
    f'batch, track: the others were done), {_STOPPED}. Tab completion: '
    'eval "$(agrisort-logs completion bash)" (or zsh; fish: '
    "agrisort-logs completion fish | source)."
)
"""The ``--help`` epilog of ``agrisort-logs`` itself."""

Command = Callable[[argparse.Namespace], int]
"""A subcommand's entry point: the parsed arguments in, the exit code out."""


def one_line(err: BaseException | str) -> str:
    """An error message on one line."""
    return " ".join(str(err).split())


def print_error(err: BaseException | str) -> None:
    """Print ``agrisort-logs: error: <message>`` on standard error."""
    print(f"agrisort-logs: error: {one_line(err)}", file=sys.stderr)


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, except that a paragraph with indented lines (the examples) stays as written.

    Other paragraphs (separated by a blank line) are wrapped to the terminal's width, as by default.
    """

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = []
        for paragraph in text.split("\n\n"):
            lines = paragraph.splitlines()
            if any(line.startswith(" ") for line in lines):
                paragraphs.append("\n".join(indent + line for line in lines))
            else:
                paragraphs.append(
                    textwrap.fill(" ".join(paragraph.split()), width, initial_indent=indent,
                                  subsequent_indent=indent)
                )
        return "\n\n".join(paragraphs)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other error of the tool.

    Its ``--help`` ends with the exit codes (:data:`EXIT_CODES` unless an ``epilog`` is given), wrapped
    at 80 columns already, so that a ``RawDescriptionHelpFormatter`` (which keeps line breaks as they
    are) shows them as readably as the default formatter (which wraps again), and then with the
    ``examples`` given, one command a line.

    Args:
        *args: As for ``argparse.ArgumentParser``.
        examples: Typical command lines (a ``# comment`` may follow one), shown last in ``--help``.
        **kwargs: As for ``argparse.ArgumentParser``; the formatter is :class:`HelpFormatter` by default.
    """

    def __init__(self, *args: Any, examples: Sequence[str] = (), **kwargs: Any) -> None:
        epilog = kwargs.get("epilog") or textwrap.fill(EXIT_CODES, 80)
        if examples:
            epilog += "\n\nexamples:\n" + "\n".join(f"  {line}" for line in examples)
        kwargs["epilog"] = epilog
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Exit with code 2 and a one-line message naming the help to read."""
        self.exit(2, f"agrisort-logs: error: {one_line(message)} (see {self.prog} --help)\n")


def tracking_flags(p: argparse.ArgumentParser) -> None:
    """Add --preset, --cmc, --min-score and --no-progress."""
    p.add_argument("--preset", choices=PRESETS, default="default", help="tracker preset (default: default)")
    p.add_argument(
        "--cmc", choices=CMC_METHODS, default=None, help="camera-motion method (default: lk-affine)"
    )
    p.add_argument("--min-score", type=float, default=None, metavar="S", help="ignore detections below S")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def config_from(args: argparse.Namespace) -> TrackerConfig:
    """The tracker settings the tracking flags ask for.

    Raises:
        UsageError: --min-score is outside 0..1.
    """
    over: dict[str, object] = {}
    if args.cmc is not None:
        over["cmc"] = args.cmc
    if args.min_score is not None:
        if not 0.0 <= args.min_score <= 1.0:
            raise UsageError(f"--min-score must be between 0 and 1, got {args.min_score}")
        over["min_score"] = args.min_score
    return TrackerConfig.preset(args.preset, **over)


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars on a terminal unless --no-progress."""
    return not args.no_progress and sys.stderr.isatty()


def pairs(values: list[str], flag: str) -> dict[str, str]:
    """``[IMAGE_TOPIC=]VALUE`` flags as {image topic or "": value}.

    Raises:
        UsageError: A value is malformed or a camera is given twice.
    """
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


def row_flags(p: argparse.ArgumentParser) -> None:
    """The options saying which vineyard row each part of a recording belongs to, and where its depth is."""
    g = p.add_argument_group(
        "rows and sizes",
        "Which row each bunch is counted in: by default one recording is one row, named after it. "
        "--row-topic, then --rows, then --row-from-metadata, then --row-id take precedence in that order; "
        "--gnss-topic with --row-map places each bunch on the nearest row line instead.",
    )
    g.add_argument("--row-id", metavar="ID", help="the row of the whole recording (default: its name)")
    g.add_argument("--row-from-metadata", metavar="KEY", help="a metadata key holding the row id (MCAP)")
    g.add_argument(
        "--rows",
        type=Path,
        metavar="CSV",
        help="time ranges per row: columns recording,row_id,start,end (ISO-8601 or nanoseconds)",
    )
    g.add_argument(
        "--row-topic", metavar="TOPIC", help="std_msgs/String or Int32 topic whose latest value is the row"
    )
    g.add_argument("--gnss-topic", metavar="TOPIC", help="sensor_msgs/NavSatFix topic of the robot")
    g.add_argument(
        "--row-map", type=Path, metavar="GEOJSON", help="row lines (LineString features with a row_id)"
    )
    g.add_argument(
        "--gnss-tolerance",
        type=float,
        default=3.0,
        metavar="M",
        help="farthest a bunch's position may be from its row line, in metres (default 3)",
    )
    g.add_argument(
        "--depth-topic",
        metavar="TOPIC",
        help="depth aligned to the colour camera (16UC1, 32FC1, compressedDepth); default: the recording's "
        "aligned_depth_to_color topic if any; '' for none",
    )
    g.add_argument(
        "--camera-side",
        choices=("left", "right"),
        help="which way the depth camera looks from the robot: with GNSS, a row map and depth, each bunch "
        "gets a place on its row, and `yield` counts a bunch seen from both sides or on two passes once",
    )
    g.add_argument(
        "--camera-info-topic",
        metavar="TOPIC",
        help="the colour camera's CameraInfo (default: camera_info beside the image topic)",
    )


def rows_from(args: argparse.Namespace) -> RowOptions:
    """The row options of parsed :func:`row_flags`.

    Raises:
        UsageError: A file named does not exist, or the options do not fit together.
    """
    from agrisort_logs.pipeline.sensors import RowOptions

    for flag, path in (("--rows", args.rows), ("--row-map", args.row_map)):
        if path is not None and not path.is_file():
            raise UsageError(f"{flag} {path}: no such file")
    if args.row_map is not None and not args.gnss_topic:
        raise UsageError("--row-map needs --gnss-topic (the robot's NavSatFix topic)")
    if not args.gnss_tolerance > 0:
        raise UsageError(f"--gnss-tolerance must be positive, got {args.gnss_tolerance}")
    return RowOptions(
        row_id=args.row_id,
        row_from_metadata=args.row_from_metadata,
        rows_csv=args.rows,
        row_topic=args.row_topic,
        gnss_topic=args.gnss_topic,
        row_map=args.row_map,
        gnss_tolerance_m=args.gnss_tolerance,
        depth_topic=args.depth_topic,
        camera_info_topic=args.camera_info_topic,
        camera_side=args.camera_side,
    )


def model_flags(p: argparse.ArgumentParser) -> None:
    """The options of a detector run by the tool (``--model``)."""
    g = p.add_argument_group(
        "detector",
        "Run a YOLOv5 / YOLOv8 / YOLO11 export on every frame instead of reading detections from the "
        "recording (its own detections topic is then only copied). Needs the detect extra: "
        "pip install 'agrisort-logs[detect]'.",
    )
    g.add_argument("--model", type=Path, metavar="PATH", help="a TorchScript (.torchscript) or ONNX export")
    g.add_argument("--imgsz", type=int, metavar="N", help="input size where the export fixes none")
    g.add_argument("--conf", type=float, default=0.25, help="smallest score kept (default 0.25)")
    g.add_argument("--iou", type=float, default=0.45, help="NMS IoU (default 0.45)")
    g.add_argument("--classes", nargs="+", default=[], metavar="C", help="class indexes or names to keep")
    g.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    g.add_argument(
        "--batch", type=int, metavar="N", help="frames per model call (default 4 on cpu, 16 on cuda)"
    )
    g.add_argument(
        "--trust-model",
        action="store_true",
        help="allow a pickled training checkpoint (.pt): loading it runs code from the file",
    )
    g.add_argument(
        "--save-detections",
        action="store_true",
        help="write the model's detections as <image topic>/agrisort/detections in the annotated copy",
    )


def model_from(args: argparse.Namespace) -> ModelOptions | None:
    """The detector options of parsed :func:`model_flags` (None without ``--model``).

    Raises:
        UsageError: A value is out of range, the file is missing, or a detections flag is given too.
    """
    from agrisort_logs.detect import ModelOptions

    if args.model is None:
        for flag in ("save_detections", "trust_model"):
            if getattr(args, flag):
                raise UsageError(f"--{flag.replace('_', '-')} needs --model")
        return None
    if not args.model.is_file():
        raise UsageError(f"--model {args.model}: no such file")
    if getattr(args, "detections", None) or getattr(args, "detections_topic", None):
        raise UsageError("--model runs the detector itself: leave out --detections and --detections-topic")
    if not 0 < args.conf < 1 or not 0 < args.iou <= 1:
        raise UsageError(f"--conf must be in (0, 1) and --iou in (0, 1], got {args.conf} and {args.iou}")
    if (args.batch is not None and args.batch < 1) or (args.imgsz is not None and args.imgsz < 32):
        raise UsageError("--batch must be >= 1 and --imgsz >= 32")
    device = str(args.device)
    if device != "cpu" and not (device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit())):
        raise UsageError(f"--device must be cpu, cuda or cuda:N, got {device!r}")
    return ModelOptions(
        path=args.model,
        device=device,
        imgsz=args.imgsz,
        conf=args.conf,
        iou=args.iou,
        classes=[str(c) for c in args.classes],
        batch=args.batch,
        trust_model=args.trust_model,
        save_detections=args.save_detections,
    )
