"""Outputs appear whole or not at all: a full disk, SIGTERM, Ctrl-C and SIGKILL, in real subprocesses."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from recordings import file_state, render

from converters.recording import sequence_to_recording, write_frames_recording

pytestmark = pytest.mark.slow  # whole process runs killed, interrupted, out of disk

RUN = "from agrisort_logs.cli import main; raise SystemExit(main())"
LIMITED = (
    "import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
    "n = int(sys.argv.pop(1)); resource.setrlimit(resource.RLIMIT_FSIZE, (n, n)); " + RUN
)


def _cli(*argv: str | Path, limit: int | None = None) -> subprocess.CompletedProcess[str]:
    code = RUN if limit is None else LIMITED
    extra = [] if limit is None else [str(limit)]
    return subprocess.run(
        [sys.executable, "-c", code, *extra, *map(str, argv)], capture_output=True, text=True, timeout=300
    )


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.name.startswith(".")) if out.exists() else []


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("small")
    return sequence_to_recording(render(root / "seq"), root / "rec.mcap").path


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if not line.startswith("agrisort-logs: warning:")]
    assert len(lines) == 1, err
    assert lines[0].startswith("agrisort-logs: error: ") and "Traceback" not in err
    return lines[0]


def test_a_full_disk_is_one_line_and_leaves_no_outputs(small: Path, tmp_path: Path) -> None:
    ok = _cli("process", small, "--out", tmp_path / "ok", "--no-progress")
    assert ok.returncode == 0, ok.stderr
    sizes = sorted(p.stat().st_size for p in (tmp_path / "ok" / "rec").iterdir())
    before = file_state(small)
    for limit in (4096, sizes[-1] - 1):  # full early (the first chunk), full at the end (the biggest file)
        out = tmp_path / f"full-{limit}"
        res = _cli("process", small, "--out", out, "--no-progress", limit=limit)
        assert res.returncode == 1, res.stderr  # the recording failed (and process went on: none was left)
        line = _one_error_line(res.stderr)
        assert "cannot write" in line and str(out) in line
        assert not (out / "rec").exists() and _leftovers(out) == []
    assert file_state(small) == before  # the input is never touched


def test_a_failed_rerun_keeps_the_earlier_outputs(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _cli("process", small, "--out", out, "--no-progress").returncode == 0
    earlier = file_state(out / "rec")
    res = _cli("process", small, "--out", out, "--no-progress", limit=4096)
    assert res.returncode == 1
    assert file_state(out / "rec") == earlier and _leftovers(out) == []


def test_a_folder_with_other_files_is_not_replaced(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "rec").mkdir(parents=True)
    (out / "rec" / "notes.txt").write_text("mine\n")
    res = _cli("process", small, "--out", out, "--no-progress")
    assert res.returncode == 1 and "notes.txt" in _one_error_line(res.stderr)
    assert sorted(p.name for p in (out / "rec").iterdir()) == ["notes.txt"] and _leftovers(out) == []


@pytest.fixture(scope="module")
def long(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording that takes a few seconds to process, so that a signal lands mid-run."""
    root = tmp_path_factory.mktemp("long")
    rng = np.random.default_rng(3)
    base = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)

    def frames() -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        for k in range(1500):
            img = np.roll(base, 2 * k, axis=1)
            yield k, img, np.array([[10.0 + k % 50, 20.0, 60.0 + k % 50, 90.0]]), np.array([0.9])

    return write_frames_recording(frames(), root / "long.mcap", fps=30).path


def _start(rec: Path, out: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", RUN, "process", str(rec), "--out", str(out), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not any(n.endswith(".tmp") for n in _leftovers(out)):  # the staging folder is there: mid-run
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.3)
    return proc


@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [
        pytest.param(signal.SIGTERM, 143, "terminated", id="sigterm"),
        pytest.param(signal.SIGINT, 130, "interrupted", id="ctrl-c"),
    ],
)
def test_a_signal_mid_run_is_one_line_and_leaves_nothing(
    long: Path, tmp_path: Path, sig: signal.Signals, code: int, word: str
) -> None:
    out = tmp_path / "out"
    proc = _start(long, out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert word in _one_error_line(err) and "KeyboardInterrupt" not in err
    assert not (out / "long").exists() and _leftovers(out) == []


def test_a_killed_run_s_staging_folder_is_removed_by_the_next_run(long: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start(long, out)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    stale = _leftovers(out)
    assert stale and not (out / "long").exists()  # SIGKILL cannot be cleaned up after ...
    res = _cli("process", long, "--out", out, "--no-progress")
    assert res.returncode == 0, res.stderr
    assert _leftovers(out) == []  # ... but the next run removes it
    assert {p.name for p in (out / "long").iterdir()} >= {"annotated.mcap", "summary.json", "tracks.parquet"}
