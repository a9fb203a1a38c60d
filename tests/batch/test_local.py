"""``agrisort-logs batch`` on the local engine: real recordings, a corrupt one, resume, merged tables."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
from pathlib import Path
from typing import Any

import psutil
import pytest
from batch.kit import (
    GOOD,
    assert_same_outputs,
    batch_json,
    cli_command,
    copy_tree,
    installed,
    recording_of,
    run_cli,
    run_subprocess,
    statuses,
    table,
    wait_for,
)

from converters.recording import sequence_to_recording

pytestmark = pytest.mark.slow  # batches of real recordings on the local pool, workers killed and resumed


@pytest.fixture(scope="module")
def first(recs: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, dict[str, Any]]:
    """One batch over the folder of recordings, on 2 local workers: (OUT, exit code, printed JSON)."""
    out = tmp_path_factory.mktemp("batch") / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = run_cli(["batch", str(recs), "--out", str(out), "--workers", "2", "--json", "--no-progress"])
    return out, rc, json.loads(printed.getvalue())


def _mtimes(out: Path) -> dict[str, int]:
    return {n: (out / n / "summary.json").stat().st_mtime_ns for n in installed(out)}


def test_every_recording_is_processed_and_the_corrupt_one_fails_alone(
    first: tuple[Path, int, dict[str, Any]], reference: Path
) -> None:
    out, rc, printed = first
    assert rc == 1  # some failed
    assert printed == batch_json(out)
    assert statuses(out) == {**dict.fromkeys(GOOD, "done"), "bad": "failed"}
    bad = next(e for e in printed["recordings"] if e["name"] == "bad")
    assert bad["error_type"] == "RecordingError" and "bad.mcap" in bad["error"] and "\n" not in bad["error"]
    assert bad["attempts"] == 1  # our own errors are not retried
    assert not (out / "bad").exists()
    for name in GOOD:
        assert_same_outputs(out / name, reference / name)
    totals = printed["totals"]
    assert (totals["done"], totals["failed"], totals["skipped"], totals["recordings"]) == (5, 1, 0, 6)
    assert totals["frames"] == sum(e["frames"] for e in printed["recordings"]) == 60 + 45 + 36 + 30 + 24
    assert printed["state"] == "complete"
    done = [e for e in printed["recordings"] if e["status"] == "done"]
    assert all(e["timings_s"]["task"] > 0 and e["worker"]["peak_rss_mb"] > 0 for e in done)
    assert len({e["worker"]["pid"] for e in done}) == 2  # two workers, each reused
    assert sorted(p.name for p in (out / ".batch").iterdir() if p.name != "lock") == [
        f"{n}.json" for n in GOOD
    ]


def test_the_merged_tables_are_the_recordings_tables_merged_as_yield_does(
    first: tuple[Path, int, dict[str, Any]], tmp_path: Path
) -> None:
    out, _, _ = first
    merged = table(out / "bunches.parquet")
    assert merged.num_rows == sum(table(out / n / "bunches.parquet").num_rows for n in GOOD)
    assert sorted(set(merged.column("recording").to_pylist())) == list(GOOD)
    by_yield = tmp_path / "by-yield"
    order = [n for n, s in statuses(out).items() if s == "done"]  # the batch's order
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli(["yield", *[str(out / n) for n in order], "--write", str(by_yield)]) == 0
    assert table(out / "yield.parquet").equals(table(by_yield / "yield.parquet"))
    assert merged.equals(table(by_yield / "bunches.parquet"))


def test_a_second_run_skips_what_is_done_and_force_redoes_it(
    first: tuple[Path, int, dict[str, Any]], recs: Path, tmp_path: Path
) -> None:
    out = copy_tree(first[0], tmp_path / "out")
    before = _mtimes(out)
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli(["batch", str(recs), "--out", str(out), "--no-progress"]) == 1
    assert statuses(out) == {**dict.fromkeys(GOOD, "skipped"), "bad": "failed"}
    assert _mtimes(out) == before
    assert table(out / "yield.parquet").equals(table(first[0] / "yield.parquet"))
    skipped = batch_json(out)["recordings"][0]
    assert skipped["frames"] == 60 and skipped["skip_reason"].startswith("outputs complete")
    good = [str(recording_of(recs, n)) for n in ("a", "b")]
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli(["batch", *good, "--out", str(out), "--no-progress", "--force", "--workers", "1"]) == 0
    assert statuses(out) == {"a": "done", "b": "done"}
    assert all(_mtimes(out)[n] != before[n] for n in ("a", "b"))
    assert batch_json(out)["recordings"][0]["redo_reason"] == "--force"


def test_the_largest_recordings_run_first_and_batch_json_keeps_the_given_order(
    demo_seq: Path, tmp_path: Path
) -> None:
    recs = tmp_path / "recs"
    recs.mkdir()
    frames = {"p": 12, "q": 40, "r": 24}  # named against their sizes: p smallest, q largest
    for name, n in frames.items():
        sequence_to_recording(demo_seq, recs / f"{name}.mcap", max_frames=n)
    out = tmp_path / "out"
    with contextlib.redirect_stdout(io.StringIO()):
        rc = run_cli(["batch", str(recs), "--out", str(out), "--workers", "1", "--no-progress"])
    assert rc == 0
    # one worker runs them one at a time in the order they were started: largest first
    installed_at = {n: (out / n / "summary.json").stat().st_mtime_ns for n in frames}
    assert sorted(frames, key=installed_at.__getitem__) == ["q", "r", "p"]
    assert [e["name"] for e in batch_json(out)["recordings"]] == ["p", "q", "r"]
    assert [e["frames"] for e in batch_json(out)["recordings"]] == [12, 40, 24]


def test_a_changed_recording_or_setting_is_done_again(demo_seq: Path, tmp_path: Path) -> None:
    rec = sequence_to_recording(demo_seq, tmp_path / "r.mcap", max_frames=20).path
    out = tmp_path / "out"
    argv = ["batch", str(rec), "--out", str(out), "--no-progress", "--workers", "1"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli(argv) == 0
        assert run_cli(argv) == 0
        assert statuses(out) == {"r": "skipped"}
        st = Path(rec).stat()
        os.utime(rec, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
        assert run_cli(argv) == 0
        assert batch_json(out)["recordings"][0]["redo_reason"] == "the recording changed"
        assert run_cli([*argv, "--min-score", "0.4"]) == 0
        assert (
            batch_json(out)["recordings"][0]["redo_reason"] == "the settings or the software version changed"
        )
        assert run_cli([*argv, "--min-score", "0.4"]) == 0
        assert statuses(out) == {"r": "skipped"}


def test_a_manifest_gives_rows_that_add_up_over_recordings(
    recs: Path, tmp_path: Path, reference: Path
) -> None:
    manifest = tmp_path / "season.yaml"
    manifest.write_text(
        f"- path: {os.path.relpath(recs / 'a.mcap', tmp_path)}\n  row_id: R1\n"
        f"- path: {recs / 'sub' / 'd.mcap'}\n  row_id: R1\n"
        f"- path: {recs / 'c.mcap'}\n  row_id: R2\n"
    )
    out = tmp_path / "out"
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli(["batch", str(manifest), "--out", str(out), "--no-progress"]) == 0
    rows = {r["row_id"]: r for r in table(out / "yield.parquet").to_pylist()}
    per = {n: table(reference / n / "bunches.parquet").num_rows for n in ("a", "c", "d")}
    assert rows["R1"]["bunches"] == per["a"] + per["d"] and rows["R1"]["recordings"] == ["a", "d"]
    assert rows["R2"]["bunches"] == per["c"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["{recs}/nope.mcap"], "no such file"),
        (["{recs}/notes.txt"], "not a recording"),
        (["{recs}", "--workers", "0"], "--workers must be at least 1"),
        (["{recs}", "--retries", "-1"], "--retries must be 0 or more"),
        (["{recs}", "--engine", "dask"], "no engine 'dask'"),
        (["{recs}", "--address", "auto"], "--address is for --engine ray"),
        (["{recs}", "--min-score", "3"], "--min-score"),
    ],
)
def test_usage_errors_exit_2_with_one_line(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    args = [a.format(recs=recs) for a in argv]
    assert run_cli(["batch", *args, "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("agrisort-logs: error: ") and message in err[0]
    assert not (tmp_path / "out").exists()  # refused before anything was written


def _fingerprinted(out: Path) -> list[str]:
    """The recordings finished: output folder installed, fingerprint stored."""
    return [n for n in installed(out) if (out / ".batch" / f"{n}.json").is_file()]


def _children(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def test_a_batch_killed_mid_way_resumes_without_redoing_what_finished(
    recs: Path, tmp_path: Path, first: tuple[Path, int, dict[str, Any]]
) -> None:
    out = tmp_path / "out"
    cmd = [*cli_command(tmp_path), "batch", str(recs), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        done_first = wait_for(lambda: _fingerprinted(out), what="a first finished recording")
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    wait_for(lambda: not any(w.is_running() and w.status() != "zombie" for w in workers), 30, "workers to go")
    finished = _fingerprinted(out)  # an output folder installed but not yet fingerprinted is done again
    assert done_first and set(done_first) <= set(finished) and len(finished) < len(GOOD)
    before = _mtimes(out)
    result = run_subprocess([*cli_command(tmp_path), "batch", str(recs), "--out", str(out), "--workers", "2"])
    assert result.returncode == 1, result.stderr
    assert "batch: [" in result.stderr  # plain progress lines: standard error is not a terminal
    state = statuses(out)
    assert {n for n, s in state.items() if s == "skipped"} == set(finished)
    assert {n for n, s in state.items() if s == "done"} == set(GOOD) - set(finished)
    assert {n: before[n] for n in finished} == {n: _mtimes(out)[n] for n in finished}
    assert not [p.name for p in out.iterdir() if p.name.endswith((".tmp", ".old"))]
    for name in ("bunches.parquet", "yield.parquet"):
        assert table(out / name).equals(table(first[0] / name))


@pytest.mark.parametrize("retries", [1, 0])
def test_a_worker_killed_mid_task_is_retried_with_the_same_result(
    recs: Path, tmp_path: Path, reference: Path, retries: int
) -> None:
    out = tmp_path / "out"
    a, b = (str(recording_of(recs, n)) for n in ("a", "b"))
    cmd = [*cli_command(tmp_path), "batch", a, b, "--out", str(out), "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(
        [*cmd, "--retries", str(retries)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        staging = wait_for(lambda: list(out.glob(".a.*.tmp")), what="the first recording's staging folder")
        os.kill(int(staging[0].name.split(".")[2]), signal.SIGKILL)  # .a.<pid>.<random>.tmp: the worker
        assert proc.wait(120) == (0 if retries else 1)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    entry = {e["name"]: e for e in batch_json(out)["recordings"]}
    assert entry["b"]["status"] == "done" and entry["b"]["attempts"] == 1
    if retries:
        assert entry["a"]["status"] == "done" and entry["a"]["attempts"] == 2
        assert_same_outputs(out / "a", reference / "a")
    else:
        assert entry["a"]["status"] == "failed" and entry["a"]["error_type"] == "WorkerDied"
        assert "died" in entry["a"]["error"] and not (out / "a").exists()


def test_sigterm_stops_the_workers_and_drops_their_partial_outputs(recs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = [*cli_command(tmp_path), "batch", str(recs), "--out", str(out), "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(  # a staging folder: not the temporary file of a batch.json being written
            lambda: installed(out) and [p for p in out.glob(".*.tmp") if p.is_dir()],
            what="a finished and a running one",
        )
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err and "Traceback" not in err
    wait_for(lambda: not any(w.is_running() and w.status() != "zombie" for w in workers), 10, "workers to go")
    assert not list(out.glob(".*.tmp"))  # the recordings being processed left nothing
    report = batch_json(out)
    assert report["state"] == "interrupted"
    assert {n for n, s in statuses(out).items() if s == "done"} <= set(installed(out))
    assert "pending" in statuses(out).values()
