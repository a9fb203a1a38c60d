"""Each recording gets an output folder of its own, whatever its name or how it was given."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from recordings import file_state, render

from agrisort_logs.cli import main
from agrisort_logs.pipeline.naming import output_names
from converters.recording import sequence_to_recording


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return render(tmp_path_factory.mktemp("seq"))


def _summary(out: Path, name: str) -> dict[str, object]:
    data: dict[str, object] = json.loads((out / name / "summary.json").read_text())
    return data


@pytest.mark.slow
def test_two_recordings_with_one_stem_keep_both_results(
    seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    a = sequence_to_recording(seq, tmp_path / "a" / "rec.mcap").path
    b = sequence_to_recording(seq, tmp_path / "b" / "rec.mcap", max_frames=8).path
    out = tmp_path / "out"
    assert main(["process", str(a), str(b), "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a-rec", "b-rec"]
    assert sum("shares the name rec" in r.getMessage() for r in caplog.records) == 2
    for name, frames in (("a-rec", 12), ("b-rec", 8)):
        s = _summary(out, name)
        assert s["output_name"] == name and "shares the name rec" in str(s["output_name_reason"])
        assert s["cameras"][0]["frames_read"] == frames  # type: ignore[index]
        assert set(pq.read_table(out / name / "tracks.parquet")["recording"].to_pylist()) == {name}


def test_an_mcap_and_a_bag_with_one_stem_do_not_mix(seq: Path, tmp_path: Path) -> None:
    m = sequence_to_recording(seq, tmp_path / "x.mcap").path
    b = sequence_to_recording(seq, tmp_path / "x.bag", fmt="ros1").path
    out = tmp_path / "out"
    assert main(["process", str(m), str(b), "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["x-bag", "x-mcap"]
    assert (out / "x-mcap" / "annotated.mcap").is_file() and (out / "x-bag" / "annotated.bag").is_file()
    assert not (out / "x-mcap" / "annotated.bag").exists()


def test_a_bag_folder_given_as_dot(seq: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = sequence_to_recording(seq, tmp_path / "field_bag", fmt="ros2-mcap").path
    before = file_state(bag)
    monkeypatch.chdir(bag)
    out = tmp_path / "out"
    assert main(["process", ".", "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["field_bag"]
    assert set(pq.read_table(out / "field_bag" / "tracks.parquet")["recording"].to_pylist()) == {"field_bag"}
    # --out . would put the outputs into the bag folder itself: refused (the recording failed: exit code 1),
    # and the bag is left as it was
    assert main(["process", ".", "--out", ".", "--no-progress"]) == 1
    assert file_state(bag) == before and len(os.listdir(bag)) == len(before)


def test_the_same_recording_twice_is_processed_once(
    seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    rec = sequence_to_recording(seq, tmp_path / "rec.mcap").path
    out = tmp_path / "out"
    assert (
        main(["process", str(rec), str(tmp_path / "." / "rec.mcap"), "--out", str(out), "--no-progress"]) == 0
    )
    captured = capsys.readouterr()
    assert any("given twice" in r.getMessage() for r in caplog.records)
    assert sorted(p.name for p in out.iterdir()) == ["rec"]
    assert sum(line.startswith("| rec.mcap") for line in captured.out.splitlines()) == 1


def test_errors_alone_print_no_empty_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["process", str(tmp_path / "none.mcap"), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "none.mcap" in captured.err


NAMES = [
    pytest.param(["a/rec.mcap"], ["rec"], id="one"),
    pytest.param(["a/rec.mcap", "b/rec.mcap"], ["a-rec", "b-rec"], id="same-stem-two-folders"),
    pytest.param(["a/x.mcap", "a/x.bag"], ["x-mcap", "x-bag"], id="same-stem-two-kinds"),
    pytest.param(["a/r.mcap", "b/a/r.mcap", "c/a/r.mcap"], ["a-r", "a-r-2", "a-r-3"], id="then-numbered"),
]


@pytest.mark.parametrize(("paths", "names"), NAMES)
def test_output_names(tmp_path: Path, paths: list[str], names: list[str]) -> None:
    got = output_names([tmp_path / p for p in paths])
    assert [n for n, _ in got] == names
    assert all(bool(reason) == (name not in ("rec",)) for name, reason in got)
