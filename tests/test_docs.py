"""The docs site (``docs/``, ``mkdocs.yml``): built strictly, the command reference current, every link and
anchor resolving, every ``TrackerConfig`` field linked to its section, and the README kept short.

The README's own lines are run by ``tests/test_readme.py``; the docs' command lines are parsed here by the
real parsers (the command line's, the benchmarks'), since the docs describe runs of minutes to hours.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
import yaml
from markdown.extensions.toc import slugify

from agrisort_logs.cli import build_parser
from agrisort_logs.cli.reference import PAGE, update_reference
from tracker import TrackerConfig

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = sorted(DOCS.glob("*.md"))
README_MAX_LINES = 250
WORK_ITEMS = re.compile(r"\b(issue|session|ticket|work item|TODO)s?\b", re.IGNORECASE)


def _headings(text: str) -> list[str]:
    """The markdown headings of a page, outside fenced code."""
    out, code = [], False
    for line in text.split("\n"):
        if line.startswith("```"):
            code = not code
        elif not code and re.match(r"^#{1,6} ", line):
            out.append(line.lstrip("#").strip())
    return out


def _anchors(page: Path) -> set[str]:
    """The anchors MkDocs makes for a page's headings (Python-Markdown's toc slugs)."""
    return {slugify(re.sub(r"[`*]", "", h), "-") for h in _headings(page.read_text(encoding="utf-8"))}


def _nav_pages(nav: object) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, list):
        return [p for item in nav for p in _nav_pages(item)]
    if isinstance(nav, dict):
        return [p for value in nav.values() for p in _nav_pages(value)]
    return []


def _mkdocs_config() -> dict[str, object]:
    return dict(yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8")))


def _build(root: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )


def test_command_reference_is_current() -> None:
    assert update_reference(ROOT / PAGE, check=True), "run: python -m agrisort_logs.cli.reference"


def test_the_readme_is_short() -> None:
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines; move the rest to docs/"


def test_every_page_is_in_the_nav_and_no_page_is_titled_after_work_items() -> None:
    config = _mkdocs_config()
    assert config["theme"] == {"name": "material", "features": config["theme"]["features"]}  # type: ignore[index]
    nav = _nav_pages(config["nav"])
    assert sorted(nav) == sorted(p.name for p in PAGES)
    for page in PAGES:
        for heading in _headings(page.read_text(encoding="utf-8")):
            assert not WORK_ITEMS.search(heading), f"{page.name}: heading {heading!r}"
    for title in re.findall(r"^\s*- ([^:]+):", (ROOT / "mkdocs.yml").read_text(encoding="utf-8"), re.M):
        assert not WORK_ITEMS.search(title), title


def test_the_strict_build_passes_and_a_broken_link_fails_it(tmp_path: Path) -> None:
    built = _build(ROOT, tmp_path / "site")
    assert built.returncode == 0, built.stderr[-3000:]
    assert (tmp_path / "site" / "presets" / "index.html").is_file()
    for broken in ("[a page](no-such-page.md)", "[an anchor](presets.md#no-such-section)"):
        copy = tmp_path / "copy"
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(DOCS, copy / "docs")
        shutil.copy(ROOT / "mkdocs.yml", copy / "mkdocs.yml")
        with (copy / "docs" / "rows.md").open("a", encoding="utf-8") as f:
            f.write(f"\nSee {broken}.\n")
        failed = _build(copy, tmp_path / "site-broken")
        assert failed.returncode != 0, f"{broken}: the strict build passed"
        assert "rows.md" in failed.stderr, failed.stderr[-2000:]


def test_links_from_the_readme_into_the_docs_resolve() -> None:
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\((docs/[^)#]+\.md)(?:#([^)]+))?\)", text)
    linked = {p for p, _ in links}
    assert {"docs/index.md", "docs/commands.md", "docs/presets.md", "docs/dependencies.md"} <= linked
    for path, anchor in links:
        assert (ROOT / path).is_file(), f"README: link to {path}, which is not in the repository"
        if anchor:
            assert anchor in _anchors(ROOT / path), f"README: link to {path}#{anchor}, which no heading makes"


def _docstring_entries() -> dict[str, str]:
    """Each field's entry of ``TrackerConfig``'s Attributes section."""
    doc = TrackerConfig.__doc__ or ""
    section = doc.split("Attributes:", 1)[1]
    entries: dict[str, str] = {}
    name = ""
    for line in section.split("\n"):
        m = re.match(r"^\s{8}(\w+): (.*)$", line)
        if m:
            name = m.group(1)
            entries[name] = m.group(2)
        elif name:
            entries[name] += " " + line.strip()
    return entries


def test_every_tracker_option_links_to_its_docs_section() -> None:
    entries = _docstring_entries()
    anchors = _anchors(DOCS / "presets.md")
    for f in fields(TrackerConfig):
        entry = entries.get(f.name, "")
        link = re.search(r"docs/presets\.md#(\w+)", entry)
        assert link is not None, f"TrackerConfig.{f.name}: no docs/presets.md#... link in its docstring"
        assert link.group(1) == f.name and f.name in anchors, f"docs/presets.md has no section #{f.name}"


def _command_lines() -> list[tuple[str, str]]:
    """Every ``agrisort-logs`` command of the docs (inline spans and the lines of bash blocks) and the
    README's inline spans (its bash blocks are run by ``tests/test_readme.py``)."""
    out = []
    for page in [README, *PAGES]:
        text = page.read_text(encoding="utf-8")
        blocks = re.findall(r"^```bash\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)
        for line in "\n".join(blocks).split("\n") if page != README else []:
            if line.startswith("agrisort-logs "):
                out.append((page.name, re.sub(r"\s+#.*$", "", line)))
        for span in re.findall(r"`(agrisort-logs [^`]+)`", text):
            if len(span.split()) > 2 and not re.search(r"[<\[]|\.\.\.|\bOUT\b|RECORDING|INPUT|\bSEQ\b", span):
                out.append((page.name, span))
    return out


@pytest.mark.parametrize(("page", "command"), _command_lines())
def test_docs_commands_parse(page: str, command: str) -> None:
    command = re.split(r"\s(?:\\?\||>|;|&&)\s", command)[0]  # the part before a pipe or a redirection
    try:
        build_parser().parse_args(shlex.split(command)[1:])
    except SystemExit as err:
        pytest.fail(f"{page}: `{command}` does not parse (exit {err.code})")


def _benchmark_commands() -> list[str]:
    spans: set[str] = set()
    for page in [README, *PAGES]:
        for s in re.findall(r"`(python benchmarks/\w+\.py[^`]*)`", page.read_text(encoding="utf-8")):
            spans.add(re.sub(r"\[([^\]]*)\]", r"\1", s).strip())
    return sorted(spans)


@pytest.mark.parametrize("command", _benchmark_commands())
@pytest.mark.slow
def test_benchmark_commands_parse(command: str) -> None:
    """The benchmarks take minutes, so their command lines are checked by their own parsers (--help last)."""
    argv = shlex.split(command)[1:]
    run = subprocess.run(
        [sys.executable, *argv, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, f"docs: `{command}`: {run.stderr[-2000:]}"
    assert "usage:" in run.stdout


def test_the_files_the_docs_name_exist() -> None:
    made_by_npm = {"tests/interop/node_modules"}
    pattern = r"`((?:tests|benchmarks|tracker|agrisort_logs|converters|notebooks|scripts)/[\w./-]*)`"
    for page in [README, *PAGES]:
        for path in re.findall(pattern, page.read_text(encoding="utf-8")):
            if path.rstrip("/") not in made_by_npm:
                assert (ROOT / path).exists(), f"{page.name}: names {path}, which is not in the repository"
