"""``agrisort-logs completion``: the shell code of tab completion (argcomplete), to load in a shell."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["SHELLS", "register", "run", "shell_code"]

SHELLS = ("bash", "zsh", "fish")
"""The shells whose completion code the command prints."""

_HOW = """\
Print the code that makes SHELL complete agrisort-logs's subcommands, flags, choices and file names:

  bash, zsh:  eval "$(agrisort-logs completion bash)"     (zsh: ... completion zsh, after compinit)
  fish:       agrisort-logs completion fish | source

Put that line in ~/.bashrc, ~/.zshrc or ~/.config/fish/config.fish to have it in every shell.
"""


def register(sub: Any) -> None:
    """Add the ``completion`` subcommand to ``sub`` (argparse's subparsers)."""
    c = sub.add_parser(
        "completion",
        help='print the shell code of tab completion: eval "$(agrisort-logs completion bash)"',
        description=_HOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        examples=[
            'eval "$(agrisort-logs completion bash)"',
            "agrisort-logs completion fish | source",
        ],
    )
    c.add_argument("shell", choices=SHELLS, metavar="SHELL", help="bash, zsh or fish")
    c.set_defaults(run=run)


def shell_code(shell: str) -> str:
    """The completion code of ``agrisort-logs`` for ``shell`` (one of :data:`SHELLS`)."""
    import argcomplete

    return str(argcomplete.shellcode(["agrisort-logs"], shell=shell))


def run(args: argparse.Namespace) -> int:
    """Print the shell code."""
    code = shell_code(args.shell)
    sys.stdout.write(code if code.endswith("\n") else code + "\n")
    return 0
