"""Help that teaches: what a command does first, two or three examples last, and the examples are valid."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from agrisort_logs.cli import build_parser, main
from agrisort_logs.cli.reference import command_helps

HELPS = command_helps()
SCRIPT = Path(sys.executable).parent / "agrisort-logs"


def _examples(text: str) -> list[str]:
    _head, sep, tail = text.rstrip().rpartition("\nexamples:\n")
    assert sep, "no examples: section"
    lines = tail.splitlines()
    assert all(line.startswith("  ") for line in lines), lines
    return [line.strip() for line in lines]


@pytest.mark.parametrize("command", list(HELPS))
def test_help_starts_with_what_it_does_and_ends_with_examples(command: str) -> None:
    text = HELPS[command]
    paragraphs = text.split("\n\n")
    assert paragraphs[0].startswith(f"usage: agrisort-logs {command}".rstrip())
    assert len(paragraphs[0].splitlines()) <= 3, paragraphs[0]  # the typical use, not every flag
    first = " ".join(paragraphs[1].split())
    assert re.match(r"[A-Z][a-z]+ \S", first) and first[-1] in ".:", first  # what it does, in sentences
    examples = _examples(text)
    assert 2 <= len(examples) <= 3, examples


@pytest.mark.parametrize("command", list(HELPS))
def test_every_example_parses(command: str) -> None:
    for example in _examples(HELPS[command]):
        found = re.search(r"agrisort-logs[^\"|>#)]*", example)
        assert found, example
        argv = shlex.split(found.group(0))[1:]
        assert argv[: 1] == ([command] if command else argv[: 1]), example
        build_parser().parse_args(argv)  # exits 2 (SystemExit) on a flag or value that does not exist


def test_no_arguments_prints_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out, err = capsys.readouterr()
    assert out == HELPS[""] or out.startswith("usage: agrisort-logs")
    assert "examples:" in out and err == ""


@pytest.mark.slow
def test_the_installed_script_alone_prints_the_help() -> None:
    done = subprocess.run([str(SCRIPT)], capture_output=True, text=True, timeout=120, check=False)
    assert (done.returncode, done.stderr) == (0, "")
    assert done.stdout.startswith("usage: agrisort-logs") and "\nexamples:\n" in done.stdout
