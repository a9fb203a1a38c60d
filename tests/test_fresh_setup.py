"""The README's two commands on a fresh machine, and the built wheel on its own.

The repository's files as git sees them (tracked, plus untracked files that are not ignored: no
``.venv``, no ``out/``, no caches) are copied into a temporary folder, and the two fenced ``bash``
blocks of README.md that run ``scripts/setup.sh`` are read from the copy (exactly two, so that a README
change is checked here):

- the first (set-up, then ``agrisort-logs demo``) is run exactly, in the copy, and must print the yield
  table and the scores and write the demo's tables;
- of the second (set-up, then the test suite), the set-up half is run exactly and the test half with
  ``--collect-only -q`` appended: running the whole suite from inside the suite would recurse, so this
  checks that every test module imports and is collected in the fresh environment;
- in the same fresh environment a wheel is built (``python -m build --wheel``; no deprecation warning
  may appear), installed over the editable install, and ``agrisort-logs demo`` is run from a folder
  outside the copy, importing the package from the environment's site-packages.

pip needs the package index: the tests skip, with the reason, where pypi.org cannot be reached. The demo
needs no data (``../shared`` is not read). The pip cache (``~/.cache/pip``) is shared with the machine,
so a set-up after the first is mostly cache hits. Marked ``slow`` (deselect with ``-m "not slow"``); CI
runs them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import urllib.request
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq
import pytest

REPO = Path(__file__).resolve().parents[1]
SETUP_TIMEOUT_S = 1800  # a cold pip cache downloads torch's neighbours, Ray and the notebook stack
RUN_TIMEOUT_S = 600
PACKAGES = ("agrisort_logs", "tracker", "converters")
DEMO_TABLES = ("tracks.parquet", "yield.parquet", "bunches.parquet")

pytestmark = pytest.mark.slow


def _pypi_reachable() -> bool:
    request = urllib.request.Request("https://pypi.org/simple/pip/", method="HEAD")
    try:
        with urllib.request.urlopen(request, timeout=3) as response:
            return bool(response.status == 200)
    except OSError:  # URLError, timeouts and refused connections are all OSErrors
        return False


def _git_files(root: Path) -> list[str] | None:
    """The files git lists (tracked + untracked, not ignored), or None without git or a work tree."""
    if shutil.which("git") is None:
        return None
    listed = subprocess.run(
        ["git", "ls-files", "-z", "-co", "--exclude-standard"], cwd=root, capture_output=True, check=False
    )
    if listed.returncode != 0:
        return None
    return [name for name in listed.stdout.decode().split("\0") if name]


def _clean_env() -> dict[str, str]:
    """This process's environment without the outer virtual environment (or pytest's own settings)."""
    drop = {"VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTEST_ADDOPTS", "PYTEST_CURRENT_TEST"}
    env = {k: v for k, v in os.environ.items() if k not in drop}
    outer_bin = (REPO / ".venv" / "bin").resolve()
    env["PATH"] = os.pathsep.join(
        p for p in env.get("PATH", "").split(os.pathsep) if p and Path(p).resolve() != outer_bin
    )
    return env


def _run(argv: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` in ``cwd``, standard error merged into standard output."""
    return subprocess.run(
        argv,
        cwd=cwd,
        env=_clean_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout,
        check=False,
    )


def _bash(command: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    """Run ``command`` (a README line) as bash runs it."""
    return _run(["bash", "-c", command], cwd, timeout)


def _tail(text: str, lines: int = 60) -> str:
    return "\n".join(text.splitlines()[-lines:])


def readme_setup_commands(readme: str) -> list[str]:
    """The fenced ``bash`` blocks of the README that run ``scripts/setup.sh``, one command each."""
    blocks = re.findall(r"^```bash\n(.*?)^```", readme, flags=re.MULTILINE | re.DOTALL)
    return [block.strip() for block in blocks if "scripts/setup.sh" in block]


@dataclass(frozen=True)
class Fresh:
    """A fresh copy of the repository after the README's first command."""

    root: Path
    commands: list[str]
    demo: subprocess.CompletedProcess[str]
    copied: list[str]

    @property
    def python(self) -> Path:
        return self.root / ".venv" / "bin" / "python"


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fresh]:
    """Copy the repository, read the README's commands and run the first one exactly.

    The copy (its virtual environment is about 900 MB) is removed after the module's tests.
    """
    if not _pypi_reachable():
        pytest.skip("pypi.org is unreachable (3 s HEAD of https://pypi.org/simple/pip/): pip cannot install")
    files = _git_files(REPO)
    if files is None:
        pytest.skip(f"{REPO} is not a git work tree (or git is missing): cannot tell which files to copy")
    root = tmp_path_factory.mktemp("fresh") / "agrisort-logs"
    copied = []
    for name in files:
        src = REPO / name
        if not src.is_file():  # a tracked file deleted in the work tree
            continue
        dst = root / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst, follow_symlinks=False)
        copied.append(name)
    assert not (root / ".venv").exists() and not (root / "out").exists()
    commands = readme_setup_commands((root / "README.md").read_text(encoding="utf-8"))
    assert len(commands) == 2, f"README.md: expected two bash blocks running scripts/setup.sh, got {commands}"
    assert all("\n" not in c for c in commands), commands
    demo = _bash(commands[0], root, SETUP_TIMEOUT_S)
    yield Fresh(root=root, commands=commands, demo=demo, copied=copied)
    shutil.rmtree(root, ignore_errors=True)


def assert_demo_ran(output: str, out_dir: Path) -> None:
    """The demo printed its yield table (row-1 counted) and scores, and wrote its tables."""
    row = re.search(r"^\| row-1 \| (\d+) \| (\d+) \|", output, flags=re.MULTILINE)
    assert row is not None, f"no yield row for row-1 in the demo's output:\n{_tail(output)}"
    assert int(row.group(1)) > 0 and int(row.group(2)) > 0, row.group(0)
    assert re.search(r"^\| COMBINED \| [-\d.]+% \|", output, flags=re.MULTILINE), _tail(output)
    processed = out_dir / "processed" / "demo_row"
    for table in DEMO_TABLES:
        assert (processed / table).is_file(), f"{processed / table} missing"
    yields = pq.read_table(processed / "yield.parquet").to_pylist()
    assert [(r["row_id"], r["bunches"]) for r in yields] == [("row-1", int(row.group(1)))]
    assert pq.read_table(processed / "bunches.parquet").num_rows == int(row.group(1))
    assert pq.read_table(processed / "tracks.parquet").num_rows > 0


def test_readme_demo_command(fresh: Fresh) -> None:
    assert fresh.commands[0].startswith("bash scripts/setup.sh && "), fresh.commands[0]
    assert fresh.demo.returncode == 0, _tail(fresh.demo.stdout)
    assert fresh.python.is_file()
    assert_demo_ran(fresh.demo.stdout, fresh.root / "out" / "demo")


def test_readme_test_command_collects(fresh: Fresh) -> None:
    """The second command's set-up half exactly, then its test half with ``--collect-only -q`` appended."""
    setup, sep, tests = fresh.commands[1].partition(" && ")
    assert sep and "scripts/setup.sh" in setup and "pytest" in tests, fresh.commands[1]
    done = _bash(setup, fresh.root, SETUP_TIMEOUT_S)
    assert done.returncode == 0, _tail(done.stdout)
    collected = _bash(f"{tests} --collect-only -q", fresh.root, RUN_TIMEOUT_S)
    assert collected.returncode == 0, _tail(collected.stdout)
    assert "ERROR" not in collected.stdout, _tail(collected.stdout)
    counts = dict(re.findall(r"^(tests/\S+\.py): (\d+)$", collected.stdout, flags=re.MULTILINE))
    assert "tests/test_fresh_setup.py" in counts, _tail(collected.stdout)
    assert sum(int(n) for n in counts.values()) > 100, counts


def test_wheel_builds_installs_and_runs_the_demo_elsewhere(fresh: Fresh, tmp_path: Path) -> None:
    built = _run([str(fresh.python), "-m", "build", "--wheel"], fresh.root, RUN_TIMEOUT_S)
    assert built.returncode == 0, _tail(built.stdout)
    warnings = [line for line in built.stdout.splitlines() if "deprecat" in line.lower()]
    assert not warnings, "\n".join(warnings)
    wheels = sorted((fresh.root / "dist").glob("agrisort_logs-*.whl"))
    assert len(wheels) == 1, wheels

    names = set(zipfile.ZipFile(wheels[0]).namelist())
    tops = {name.split("/")[0] for name in names}
    dist_info = [t for t in tops if t.endswith(".dist-info")]
    assert tops - set(dist_info) == set(PACKAGES), tops
    assert f"{dist_info[0]}/licenses/LICENSE" in names
    data = {n for n in fresh.copied if n.split("/")[0] in PACKAGES and not n.endswith(".py")}
    assert "agrisort_logs/report/yield_report.ipynb" in data and "agrisort_logs/py.typed" in data
    assert data <= names, f"package files missing from the wheel: {sorted(data - names)}"

    pip = [str(fresh.python), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall"]
    installed = _run([*pip, str(wheels[0])], fresh.root, RUN_TIMEOUT_S)
    assert installed.returncode == 0, _tail(installed.stdout)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = (
        "import json, sysconfig; from importlib import resources; import agrisort_logs, tracker, converters; "
        "print(json.dumps({'purelib': sysconfig.get_path('purelib'), "
        "'files': [m.__file__ for m in (agrisort_logs, tracker, converters)], "
        "'notebook': resources.files('agrisort_logs.report').joinpath('yield_report.ipynb').is_file()}))"
    )
    where = _run([str(fresh.python), "-c", probe], elsewhere, RUN_TIMEOUT_S)
    assert where.returncode == 0, _tail(where.stdout)
    found = json.loads(where.stdout.strip().splitlines()[-1])
    purelib = Path(found["purelib"]).resolve()
    assert purelib.is_relative_to((fresh.root / ".venv").resolve()), purelib
    for file in found["files"]:
        assert Path(file).resolve().is_relative_to(purelib), f"{file} is not imported from {purelib}"
    assert found["notebook"] is True

    out = tmp_path / "wheel-demo"
    command = fresh.root / ".venv" / "bin" / "agrisort-logs"
    demo = _run([str(command), "demo", "--out", str(out)], elsewhere, RUN_TIMEOUT_S)
    assert demo.returncode == 0, _tail(demo.stdout)
    assert_demo_ran(demo.stdout, out)
    assert list(elsewhere.iterdir()) == [], "the demo wrote into its working folder despite --out"
