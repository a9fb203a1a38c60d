"""The ``agrisort-logs`` command line: one module per subcommand, each registering its own parser."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

from agrisort_logs import __version__
from agrisort_logs.cli import demo, evaluate, inspect, process, track
from agrisort_logs.cli.common import USER_ERRORS, Command, Parser, print_error

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand."""
    p = Parser(prog="agrisort-logs", description="Track grape bunches with AgriSORT and score the tracks.")
    p.add_argument("--version", action="version", version=f"agrisort-logs {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for command in (track, evaluate, process, inspect, demo):
        command.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 on bad input)."""
    logging.basicConfig(level=logging.WARNING, format="agrisort-logs: warning: %(message)s")
    args = build_parser().parse_args(argv)
    run: Command = args.run
    try:
        return run(args)
    except USER_ERRORS as err:
        print_error(err)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
