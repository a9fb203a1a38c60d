"""Outputs get the permissions ``mkdir`` and ``open`` would give them, under the umask of the run.

A staging folder from ``tempfile.mkdtemp`` is 0700 whatever the umask; renamed into place as it was, other
users (and the other nodes of a shared file system) could not read the results.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from recordings import render

from agrisort_logs.files import current_umask, make_temp_folder, temp_folder_beside, write_atomic
from converters.recording import sequence_to_recording

MASKS = [0o022, 0o077, 0o002]


@pytest.fixture(params=MASKS, ids=lambda m: f"umask{m:03o}")
def umask(request: pytest.FixtureRequest) -> Iterator[int]:
    mask: int = request.param
    old = os.umask(mask)
    try:
        yield mask
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return path.stat().st_mode & 0o777


def test_current_umask_reads_it_and_leaves_it(umask: int) -> None:
    assert current_umask() == umask
    assert current_umask() == umask


def test_temp_folders_get_the_mode_mkdir_gives(umask: int, tmp_path: Path) -> None:
    plain = tmp_path / "plain"
    plain.mkdir()
    made = make_temp_folder(tmp_path, ".x.")
    beside = temp_folder_beside(tmp_path / "bag")
    assert _mode(made) == _mode(beside) == _mode(plain) == 0o777 & ~umask
    assert made.name.startswith(".x.") and made.name.endswith(".tmp")


def test_atomic_files_get_the_mode_open_gives(umask: int, tmp_path: Path) -> None:
    write_atomic(tmp_path / "out.txt", "x")
    assert _mode(tmp_path / "out.txt") == 0o666 & ~umask


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("small")
    return sequence_to_recording(render(root / "seq"), root / "rec.mcap").path


@pytest.mark.parametrize("mask", [0o022, 0o077])
@pytest.mark.slow
def test_process_outputs_follow_the_umask(mask: int, small: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = f"import os; os.umask({mask:#o}); from agrisort_logs.cli import main; raise SystemExit(main())"
    done = subprocess.run(
        [sys.executable, "-c", code, "process", str(small), "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, done.stderr
    folder = out / "rec"
    files = [p for p in folder.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"annotated.mcap", "tracks.parquet", "summary.json"}
    folders = [out, folder, *(p for p in folder.rglob("*") if p.is_dir())]
    assert {str(p): _mode(p) for p in folders} == {str(p): 0o777 & ~mask for p in folders}
    assert {p.name: _mode(p) for p in files} == {p.name: 0o666 & ~mask for p in files}
