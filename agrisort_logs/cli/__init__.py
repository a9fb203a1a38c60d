"""The ``agrisort-logs`` command line: one module per subcommand, each registering its own parser."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from collections.abc import Sequence
from types import FrameType

from agrisort_logs import __version__
from agrisort_logs.cli import batch, convert, demo, evaluate, inspect, process, report, track, yieldcmd
from agrisort_logs.cli.common import USER_ERRORS, Command, Parser, print_error

__all__ = ["Terminated", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand."""
    p = Parser(prog="agrisort-logs", description="Track grape bunches with AgriSORT and score the tracks.")
    p.add_argument("--version", action="version", version=f"agrisort-logs {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for command in (track, evaluate, process, inspect, demo, yieldcmd, report, convert, batch):
        command.register(sub)
    return p


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C, so that every partial output is removed on the way out."""


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 on bad input, 130 on Ctrl-C, 143 on SIGTERM)."""
    logging.basicConfig(level=logging.WARNING, format="agrisort-logs: warning: %(message)s")
    args = build_parser().parse_args(argv)
    run: Command = args.run
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return run(args)
    except USER_ERRORS as err:
        print_error(err)
        return 2
    except KeyboardInterrupt:
        print_error("interrupted (Ctrl-C); the recording being processed left no outputs, finished ones stay")
        return 130
    except Terminated:
        print_error("terminated (SIGTERM); the recording being processed left no outputs, finished ones stay")
        return 143
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
