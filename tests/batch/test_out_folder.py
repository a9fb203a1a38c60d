"""One output folder, several batches: another recording's outputs are kept, two batches never share it."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import pytest
from batch.kit import batch_json, recording_of, run_cli, statuses, table

from agrisort_logs.batch import BatchItem, BatchOptions, EngineSettings, run_batch
from agrisort_logs.batch.executor import Executor, Finished
from agrisort_logs.batch.fingerprint import read_sidecar, write_sidecar
from agrisort_logs.batch.lock import OutputLock
from agrisort_logs.batch.task import TaskSpec, run_task
from agrisort_logs.pipeline.process import ProcessOptions

pytestmark = pytest.mark.slow  # batches racing over one output folder


def _batch(*argv: str) -> int:
    with contextlib.redirect_stdout(io.StringIO()):
        return int(run_cli(["batch", *argv, "--workers", "1", "--no-progress"]))


def test_a_later_batch_keeps_the_outputs_of_another_recording_of_the_same_name(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "A").mkdir()
    (tmp_path / "B").mkdir()
    shutil.copy(recording_of(recs, "a"), tmp_path / "A" / "rec.mcap")
    shutil.copy(recording_of(recs, "b"), tmp_path / "B" / "rec.mcap")  # another recording, the same name
    out = tmp_path / "S"
    assert _batch(str(tmp_path / "A"), "--out", str(out)) == 0
    before = (out / "rec" / "summary.json").stat().st_mtime_ns
    a_tracks = table(out / "rec" / "tracks.parquet")
    a_sidecar = json.loads((out / ".batch" / "rec.json").read_text())
    capsys.readouterr()
    assert _batch(str(tmp_path / "B"), "--out", str(out)) == 1
    err = capsys.readouterr().err
    assert f"{out / 'rec'} holds the outputs of another recording, {tmp_path / 'A' / 'rec.mcap'}" in err
    assert (out / "rec" / "summary.json").stat().st_mtime_ns == before
    assert table(out / "rec" / "tracks.parquet").equals(a_tracks)
    entry = batch_json(out)["recordings"][0]
    assert entry["status"] == "failed" and entry["error_type"] == "OutputConflict"
    assert table(out / "bunches.parquet").num_rows == 0  # nothing of A merged under B's batch
    # once that folder is removed, B's recording may take the name (A's sidecar alone keeps nothing)
    shutil.copytree(out / "rec", tmp_path / "kept")
    shutil.rmtree(out / "rec")
    assert _batch(str(tmp_path / "B"), "--out", str(out)) == 0
    shutil.rmtree(out / "rec")
    shutil.copytree(tmp_path / "kept", out / "rec")
    (out / ".batch" / "rec.json").write_text(json.dumps(a_sidecar))
    # the same recording moved is still the same recording: skipped, not refused
    shutil.move(tmp_path / "A", tmp_path / "A2")
    assert _batch(str(tmp_path / "A2"), "--out", str(out)) == 0
    assert statuses(out) == {"rec": "skipped"}


def test_a_second_batch_into_a_busy_output_folder_is_refused_at_once(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    with OutputLock(out):  # a batch running (the kernel's lock: another open file description conflicts)
        assert _batch(str(recording_of(recs, "c")), "--out", str(out), "--min-score", "0.5") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {out}: another batch is writing into this folder" in err[0], err
    assert "wait for it to end, or give another --out" in err[0]
    assert not (out / "c").exists() and not (out / "batch.json").exists()
    assert _batch(str(recording_of(recs, "c")), "--out", str(out)) == 0  # once it is let go of


class _Inline(Executor):
    """The tasks one by one in this process, each followed by ``after`` (what another run does meanwhile)."""

    def __init__(self, after: Path) -> None:
        self.after = after
        self._done: list[Finished] = []

    @property
    def running(self) -> int:
        return len(self._done)

    def submit(self, spec: TaskSpec) -> None:
        started = 0.0
        result = run_task(spec)
        sidecar = read_sidecar(spec.out, self.after.name)
        assert sidecar is not None
        sidecar["fingerprint"]["settings"] = "another run's settings"
        write_sidecar(spec.out, self.after.name, sidecar)
        self._done.append(Finished(spec, result, started, started))

    def wait(self) -> list[Finished]:
        out, self._done = self._done, []
        return out

    def close(self, cancel: bool = False) -> None:
        self._done.clear()


def test_a_folder_replaced_while_the_batch_runs_is_not_merged(recs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    items = [BatchItem(recording_of(recs, n)) for n in ("c", "d")]
    opts = BatchOptions(out, engine_settings=EngineSettings(workers=1))
    run_batch(items[:1], ProcessOptions(), opts)  # c done
    report = run_batch(items, ProcessOptions(), opts, executor=_Inline(out / "c"))  # c skipped, d runs
    assert report.entries["d"]["status"] == "done"
    c = report.entries["c"]
    assert c["status"] == "failed" and "changed while the batch ran" in c["error"], c
    assert set(table(out / "bunches.parquet").column("recording").to_pylist()) <= {"d"}


def _process(*argv: str) -> int:
    with contextlib.redirect_stdout(io.StringIO()):
        return int(run_cli(["process", *argv, "--no-progress"]))


def test_process_keeps_the_outputs_of_another_recording_of_the_same_name(
    recs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "A").mkdir()
    (tmp_path / "B").mkdir()
    shutil.copy(recording_of(recs, "a"), tmp_path / "A" / "rec.mcap")
    shutil.copy(recording_of(recs, "b"), tmp_path / "B" / "rec.mcap")
    out = tmp_path / "S"
    assert _process(str(tmp_path / "A" / "rec.mcap"), "--out", str(out)) == 0
    a_tracks = table(out / "rec" / "tracks.parquet")
    capsys.readouterr()
    assert _process(str(tmp_path / "B" / "rec.mcap"), "--out", str(out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"{out / 'rec'} holds the outputs of another recording, {tmp_path / 'A' / 'rec.mcap'}" in err[0]
    assert "--replace" in err[0]
    assert table(out / "rec" / "tracks.parquet").equals(a_tracks)
    # the same recording again replaces its own outputs, as a re-run should
    assert _process(str(tmp_path / "A" / "rec.mcap"), "--out", str(out)) == 0
    # --replace lets the other recording take the name
    assert _process(str(tmp_path / "B" / "rec.mcap"), "--out", str(out), "--replace") == 0
    summary = json.loads((out / "rec" / "summary.json").read_text())
    assert Path(summary["recording"]).resolve() == (tmp_path / "B" / "rec.mcap").resolve()


def test_a_signal_during_the_first_batch_json_write_still_leaves_it_interrupted(
    recs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from agrisort_logs.batch.report import BatchReport

    out = tmp_path / "out"
    real_write = BatchReport.write
    calls = []

    def interrupted_first(self: BatchReport) -> None:
        calls.append(self.state)
        if len(calls) == 1:  # the signal lands while the first batch.json is being written
            raise KeyboardInterrupt
        real_write(self)

    monkeypatch.setattr(BatchReport, "write", interrupted_first)
    item = BatchItem(recording_of(recs, "c"))
    with pytest.raises(KeyboardInterrupt):
        run_batch([item], ProcessOptions(), BatchOptions(out, engine_settings=EngineSettings(workers=1)))
    assert batch_json(out)["state"] == "interrupted"
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
