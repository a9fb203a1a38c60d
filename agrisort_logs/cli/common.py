"""What the subcommands share: one-line errors, the tracking flags, the parser class."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import NoReturn

from agrisort_logs.errors import AgrisortLogsError, UsageError
from tracker import CMC_METHODS, PRESETS, TrackerConfig, TrackerError

__all__ = [
    "USER_ERRORS",
    "Command",
    "Parser",
    "config_from",
    "one_line",
    "pairs",
    "print_error",
    "show_progress",
    "tracking_flags",
]

USER_ERRORS: tuple[type[Exception], ...] = (AgrisortLogsError, TrackerError)
"""The error roots the command line reports as one line with exit code 2 (converters' errors included)."""

Command = Callable[[argparse.Namespace], int]
"""A subcommand's entry point: the parsed arguments in, the exit code out."""


def one_line(err: BaseException | str) -> str:
    """An error message on one line."""
    return " ".join(str(err).split())


def print_error(err: BaseException | str) -> None:
    """Print ``agrisort-logs: error: <message>`` on standard error."""
    print(f"agrisort-logs: error: {one_line(err)}", file=sys.stderr)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other error of the tool."""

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
