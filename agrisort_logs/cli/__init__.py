# PYTHON_ARGCOMPLETE_OK  (argcomplete's global completion looks for this in the console script's module)
"""The ``agrisort-logs`` command line: one module per subcommand, each registering its own parser.

Exit codes: 0 done; 1 some inputs failed and the others were done (``process``, ``batch``, ``track``); 2 a
usage or input error stopped the command; 130 Ctrl-C; 143 SIGTERM. ``agrisort-logs`` alone prints the help
(exit 0).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from agrisort_logs import __version__
from agrisort_logs.cli import (
    batch,
    completion,
    convert,
    demo,
    evaluate,
    inspect,
    process,
    report,
    track,
    yieldcmd,
)
from agrisort_logs.cli.common import EXIT_CODES_MAIN, USER_ERRORS, Command, Parser, print_error
from agrisort_logs.stderr import LockedStderrHandler

__all__ = ["Terminated", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand."""
    p = Parser(
        prog="agrisort-logs",
        description="Track grape bunches with AgriSORT and score the tracks.",
        epilog=EXIT_CODES_MAIN,
        examples=[
            "agrisort-logs demo                                  # a synthetic row, end to end",
            "agrisort-logs inspect field.mcap                    # what a recording holds",
            "agrisort-logs process field.mcap --out out/field    # track it: tables and an annotated copy",
        ],
    )
    p.add_argument("--version", action="version", version=f"agrisort-logs {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for command in (demo, inspect, process, yieldcmd, report, batch, convert, track, evaluate, completion):
        command.register(sub)
    return p


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C, so that every partial output is removed on the way out."""


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    0 done; 1 some inputs failed (the others were done); 2 a usage or input error stopped the command;
    130 Ctrl-C; 143 SIGTERM. No arguments at all print the help and return 0, as ``--help`` does. Under
    the shell's tab completion (``_ARGCOMPLETE`` set), prints the
    completions and exits instead.
    """
    parser = build_parser()
    if "_ARGCOMPLETE" in os.environ:  # the shell asks for completions (agrisort-logs completion SHELL)
        import argcomplete

        argcomplete.autocomplete(parser)
    logging.basicConfig(
        level=logging.WARNING,
        format="agrisort-logs: warning: %(message)s",
        handlers=[LockedStderrHandler()],
    )
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # no subcommand: the help, and exit 0 (as --help)
        parser.print_help()
        return 0
    args = parser.parse_args(argv)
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
