"""Everything a user can type from the README is run here, in the README's order, in a fresh folder.

The folder starts with what ``agrisort-logs demo`` writes (the README's first command, whose set-up half
``tests/test_fresh_setup.py`` runs in a fresh virtual environment) and nothing else: every file a line
uses is made by an earlier line (the demo writes its labels as a CVAT export; a heredoc saves the batch
manifest). Every ``agrisort-logs`` line of a bash block is run through bash with this environment's
``agrisort-logs`` on PATH and must exit 0, and so is every ``cat > FILE <<'EOF'`` heredoc; every python
block is run and must exit 0. Lines that are not ours, or that need what the user brings (their own YOLO
model) or no test has, are listed in :data:`NOT_RUN` with the reason; an unknown line fails the test, so
that a new command cannot be added to the README unrun. After the last line, every file left in the
folder must be one that ``.gitignore`` covers (or a tracked file the README remakes). Inline
``agrisort-logs ...`` spans are parsed by the real parser in ``tests/test_docs.py``, with the docs'.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

NOT_RUN = {
    "agrisort-logs process out/demo/recordings/demo_row.mcap --out out/detected --model best.onnx": (
        "best.onnx is the user's own YOLO export, which the README says they bring (no grape model comes "
        "with the project; tests/detect runs --model on tiny ONNX models)"
    ),
    "bash scripts/setup.sh": "the two commands' set-up: tests/test_fresh_setup.py runs them in a fresh venv",
}


@dataclass(frozen=True)
class Block:
    """One fenced block of the README."""

    lang: str
    line: int  # 1-based line of the opening fence
    text: str


def _blocks(text: str) -> list[Block]:
    out: list[Block] = []
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if m:
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            out.append(Block(m.group(1), i + 1, "\n".join(lines[i + 1 : j])))
            i = j
        i += 1
    return out


HEREDOC = re.compile(r"^cat > \S+ <<'(\w+)'$")
"""A heredoc that saves a file for the next lines: ``cat > manifest.yaml <<'EOF'``, its lines, ``EOF``."""


def _commands(block: Block) -> list[tuple[int, str]]:
    """The logical lines of a bash block (continuations joined, comments cut, a heredoc whole), with their
    README line."""
    out: list[tuple[int, str]] = []
    pending = ""
    start = block.line
    heredoc: list[str] = []
    end = ""
    for k, raw in enumerate(block.text.split("\n")):
        line = raw.rstrip()
        if heredoc:
            heredoc.append(raw)
            if line == end:
                out.append((start, "\n".join(heredoc)))
                heredoc = []
            continue
        opened = HEREDOC.match(line) if not pending else None
        if opened:
            start, heredoc, end = block.line + 1 + k, [line], opened.group(1)
            continue
        if not pending:
            start = block.line + 1 + k
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        full = (pending + line).strip()
        pending = ""
        full = re.sub(r"\s+#.*$", "", full) if not full.startswith("#") else ""
        if full:
            out.append((start, full))
    return out


def _readme_items() -> list[tuple[str, Block | tuple[int, str]]]:
    items: list[tuple[str, Block | tuple[int, str]]] = []
    for block in _blocks(README.read_text(encoding="utf-8")):
        if block.lang == "bash":
            items += [("bash", c) for c in _commands(block)]
        elif block.lang == "python":
            items.append(("python", block))
    return items


def _not_run(command: str) -> str | None:
    return next((why for prefix, why in NOT_RUN.items() if command.startswith(prefix)), None)


ITEMS = _readme_items()


def _id(item: tuple[str, Block | tuple[int, str]]) -> str:
    what = item[1]
    if isinstance(what, Block):
        return f"L{what.line}-python"
    return f"L{what[0]}-{what[1][:60]}"


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, str]]]:
    """A folder holding what the demo wrote and the user's stand-in files, and the environment to run in."""
    root = tmp_path_factory.mktemp("readme")
    ray_tmp = tempfile.mkdtemp(prefix="r", dir="/tmp")  # Ray's socket paths must stay under 107 bytes
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["HOME"] = str(tmp_path_factory.mktemp("home"))  # ~/... lines write there, not in the folder
    env["RAY_TMPDIR"] = ray_tmp
    env["COLUMNS"] = "100"
    demo = subprocess.run(
        ["agrisort-logs", "demo", "--no-progress"], cwd=root, env=env, capture_output=True, text=True
    )
    assert demo.returncode == 0, demo.stderr
    assert "| row-1 | 21 | 21 |" in demo.stdout  # the count the README shows
    yield root, env
    shutil.rmtree(ray_tmp, ignore_errors=True)


@pytest.mark.slow  # the demo, then every line: about 2 minutes
@pytest.mark.parametrize("item", ITEMS, ids=[_id(i) for i in ITEMS])
def test_readme(item: tuple[str, Block | tuple[int, str]], sandbox: tuple[Path, dict[str, str]]) -> None:
    root, env = sandbox
    what = item[1]
    if isinstance(what, Block):
        run = subprocess.run(
            [sys.executable, "-c", what.text], cwd=root, env=env, capture_output=True, text=True, timeout=300
        )
        assert run.returncode == 0, f"README line {what.line}: {run.stderr[-3000:]}"
        return
    line, command = what
    why = _not_run(command)
    if why is not None:
        pytest.skip(f"README line {line}: {why}")
    known = command.startswith("agrisort-logs ") or HEREDOC.match(command.split("\n")[0])
    assert known, f"README line {line}: no rule to run {command!r}; add one"
    run = subprocess.run(
        ["bash", "-c", command], cwd=root, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, f"README line {line}: {command}\n{run.stdout[-2000:]}\n{run.stderr[-3000:]}"
    if "--json" in command and ">" not in command:  # one JSON document (process: one per line)
        docs = run.stdout.splitlines() if command.startswith("agrisort-logs process") else [run.stdout]
        assert all(json.loads(d) is not None for d in docs if d.strip())
    if "docs/tracks.jpg" in command:  # the README's picture is what this command makes
        made = cv2.imread(str(root / "docs" / "tracks.jpg"))
        kept = cv2.imread(str(ROOT / "docs" / "tracks.jpg"))
        assert made is not None and kept is not None and made.shape == kept.shape
        assert (ROOT / "docs" / "tracks.jpg").stat().st_size < 100_000  # kept small


def test_every_readme_line_has_a_rule() -> None:
    for kind, what in ITEMS:
        if kind == "bash":
            line, command = what  # type: ignore[misc]
            heredoc = HEREDOC.match(command.split("\n")[0])
            known = command.startswith("agrisort-logs ") or heredoc or _not_run(command) is not None
            assert known, f"README line {line}: {command!r}"


def _slug(title: str) -> str:
    s = title.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def test_links_inside_the_readme_resolve() -> None:
    text = README.read_text(encoding="utf-8")
    in_code = False
    slugs = set()
    for line in text.split("\n"):
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and line.startswith("#"):
            slugs.add(_slug(line.lstrip("#")))
    for target in re.findall(r"\]\(#([^)]+)\)", text):
        assert target in slugs, f"README: link to #{target}, which no heading makes"
    for path in re.findall(r"\]\((?!#|https?:)([^)#]+)(?:#[^)]*)?\)", text):  # anchors: tests/test_docs.py
        assert (ROOT / path).exists(), f"README: link to {path}, which is not in the repository"


@pytest.mark.slow
def test_the_walkthrough_leaves_only_ignored_files(sandbox: tuple[Path, dict[str, str]]) -> None:
    """Run after every README line (the order of this module): what they left is .gitignore'd or tracked."""
    root, _ = sandbox
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git work tree")
    left = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    tracked = set(listed.stdout.split())
    untracked = [name for name in left if name not in tracked]
    ignored = subprocess.run(
        ["git", "check-ignore", "--no-index", "--stdin"], cwd=ROOT, input="\n".join(untracked),
        capture_output=True, text=True,
    ).stdout.split()
    assert sorted(set(untracked) - set(ignored)) == []
