"""Tab completion (argcomplete): the installed script answers the shell's completion requests, and
``agrisort-logs completion SHELL`` prints the code that a shell loads to ask them."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agrisort_logs.cli import build_parser, main

BIN = Path(sys.executable).parent
SCRIPT = BIN / "agrisort-logs"


def complete(line: str, cwd: Path | None = None) -> list[str]:
    """What the installed ``agrisort-logs`` offers for ``line`` (the cursor at its end), as the shell asks."""
    assert SCRIPT.is_file(), f"{SCRIPT}: the console script is not installed (pip install -e .)"
    env = {
        **os.environ,
        "_ARGCOMPLETE": "1",
        "_ARGCOMPLETE_IFS": "\n",
        "COMP_LINE": line,
        "COMP_POINT": str(len(line)),
        "COMP_TYPE": "9",  # TAB
    }
    # argcomplete writes the completions on file descriptor 8, which the shell reads
    done = subprocess.run(
        ["bash", "-c", '"$0" 8>&1 1>/dev/null 2>&1', str(SCRIPT)],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return [c.strip() for c in done.stdout.split("\n") if c.strip()]


@pytest.mark.parametrize(
    ("line", "offered"),
    [
        ("agrisort-logs pro", ["process"]),
        ("agrisort-logs process --pre", ["--preset"]),
        ("agrisort-logs process x.mcap --preset ", ["default", "paper"]),
        ("agrisort-logs completion ", ["bash", "fish", "zsh"]),
    ],
    ids=["subcommand", "flag", "choice", "shell"],
)
@pytest.mark.slow
def test_the_script_completes(line: str, offered: list[str]) -> None:
    assert sorted(set(complete(line)) - {"-h", "--help"}) == offered


@pytest.mark.slow
def test_a_recording_argument_completes_as_a_file(tmp_path: Path) -> None:
    (tmp_path / "field_row.mcap").write_bytes(b"")
    (tmp_path / "field_bag").mkdir()
    assert sorted(complete("agrisort-logs inspect fie", cwd=tmp_path)) == ["field_bag/", "field_row.mcap"]


def test_completion_in_process(monkeypatch: pytest.MonkeyPatch) -> None:
    import argcomplete

    line = "agrisort-logs ba"
    for name, value in {"_ARGCOMPLETE": "1", "COMP_LINE": line, "COMP_POINT": str(len(line))}.items():
        monkeypatch.setenv(name, value)
    out = io.StringIO()
    exits: list[int] = []
    argcomplete.autocomplete(build_parser(), output_stream=out, exit_method=exits.append)
    assert exits == [0] and out.getvalue().split("\013") == ["batch "]


@pytest.mark.parametrize("shell", ["bash", "zsh", "fish"])
def test_completion_prints_the_shell_code(shell: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", shell]) == 0
    code = capsys.readouterr().out
    assert "agrisort-logs" in code
    registered = {
        "bash": "complete -o nospace -o default -o bashdefault -F _python_argcomplete agrisort-logs",
        "zsh": "compdef _python_argcomplete agrisort-logs",
        "fish": "complete --command agrisort-logs",
    }[shell]
    assert registered in code


@pytest.mark.slow
def test_bash_loads_the_code_and_completes(tmp_path: Path) -> None:
    """What ``eval "$(agrisort-logs completion bash)"`` sets up, driven as bash drives it on TAB."""
    script = r"""
eval "$(agrisort-logs completion bash)"
complete -p agrisort-logs
COMP_LINE="agrisort-logs process --pre"
COMP_POINT=${#COMP_LINE}
COMP_WORDS=(agrisort-logs process --pre)
COMP_CWORD=2
COMP_TYPE=9
_python_argcomplete agrisort-logs --pre process 2>/dev/null
printf 'offered:%s\n' "${COMPREPLY[@]}"
"""
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    bash = shutil.which("bash")
    assert bash is not None
    done = subprocess.run(
        [bash, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("complete ") and lines[0].endswith(" agrisort-logs")
    assert [line.removeprefix("offered:").strip() for line in lines[1:]] == ["--preset"]
