"""``agrisort-logs convert`` on the command line: the kind from SRC and OUT, one-line errors, exit codes."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

import agrisort_logs.cli as cli
from agrisort_logs.cli import convert as convert_cli
from converters.recording import sequence_to_recording


@pytest.fixture(autouse=True)
def with_convert(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The parser with ``convert`` (registered here until cli/__init__.py lists it)."""
    build = cli.build_parser

    def parser() -> argparse.ArgumentParser:
        p = build()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        if "convert" not in sub.choices:
            convert_cli.register(sub)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    yield


@pytest.fixture
def recording(tmp_path: Path, demo_seq: Path) -> Path:
    return sequence_to_recording(demo_seq, tmp_path / "row.mcap", max_frames=5).path


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("agrisort-logs: error: ")
    return err[0]


@pytest.mark.slow
def test_recording_both_ways(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["convert", str(recording), str(tmp_path / "row.bag")]) == 0
    assert (
        capsys.readouterr().out.strip()
        == f"recording -> a ros1 recording (10 messages): {tmp_path / 'row.bag'}"
    )
    assert cli.main(["convert", str(tmp_path / "row.bag"), str(tmp_path / "folder"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["target"] == "ros2-mcap" and printed["messages"] == 10 and printed["source_kind"] == "ros1"
    assert (tmp_path / "folder" / "metadata.yaml").is_file()
    assert (
        cli.main(
            ["convert", str(recording), str(tmp_path / "db"), "--to", "ros2-db3", "--compression", "none"]
        )
        == 0
    )
    assert list((tmp_path / "db").glob("*.db3"))


def test_footage_and_tracks_kinds(demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["convert", str(demo_seq), str(tmp_path / "seq.mcap"), "--max-frames", "3"]) == 0
    assert capsys.readouterr().out.startswith("mot-sequence -> a mcap recording (3 frames)")
    assert cli.main(["convert", str(demo_seq / "img1"), str(tmp_path / "img.bag"), "--fps", "5"]) == 0
    assert capsys.readouterr().out.startswith("images -> a ros1 recording (60 frames)")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{tmp}/missing.bag", "{tmp}/x.mcap"], "missing.bag: no such file or folder"),
        (["{rec}", "{tmp}/x.mcap", "--frame", "3"], "--frame and --png go together"),
        (
            ["{rec}", "{tmp}/x.mcap", "--to", "mot-gt"],
            "converts to mcap, ros2-mcap, ros2-db3, ros1, mot, mp4",
        ),
        (["{rec}", "{tmp}/x.db3"], "a ROS 2 SQLite bag is a folder"),
        (["{rec}", "{tmp}/x.mcap", "--label", "grape"], "--label does not apply"),
        (["{rec}", "{rec}"], "is the input recording"),
        (["{rec}", "{tmp}/x.mp4"], "no <image topic>/agrisort/annotations topic"),
        (["{rec}"], "give OUT"),
        (["{rec}", "{tmp}/x.mcap", "--fps", "1e-300"], "--fps must be between 0.01 and 10000, got 1e-300"),
        (["{rec}", "{tmp}/x.mcap", "--fps", "0"], "--fps must be between 0.01 and 10000, got 0"),
        (["{rec}", "{tmp}/x.mcap", "--fps", "inf"], "--fps must be between 0.01 and 10000, got inf"),
    ],
)
def test_errors_are_one_line_with_exit_code_2(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    argv = [a.format(tmp=tmp_path, rec=recording) for a in args]
    assert cli.main(["convert", *argv]) == 2
    assert message in _error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["row.mcap"]  # nothing written, the input kept


def test_help_lists_every_kind(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["convert", "--help"])
    text = capsys.readouterr().out
    for kind in ("recording", "video", "folder of images", "MOT sequence", "tracks.parquet", "CVAT", ".mp4"):
        assert kind in text


def test_a_sequence_whose_frame_rate_is_1e_300_is_refused(
    demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import re
    import shutil

    seq = tmp_path / "Tiny"
    shutil.copytree(demo_seq, seq)
    ini = seq / "seqinfo.ini"
    ini.write_text(re.sub(r"frameRate=[^\n]*", "frameRate=1e-300", ini.read_text()))
    assert cli.main(["convert", str(seq), str(tmp_path / "x.mcap")]) == 2
    assert "seqinfo.ini: frameRate=1e-300; give frames per second" in _error(capsys)
    assert not (tmp_path / "x.mcap").exists()
