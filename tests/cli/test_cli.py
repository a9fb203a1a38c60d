from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from agrisort_logs.cli import main
from agrisort_logs.mot import read_results


@pytest.mark.slow
def test_track_then_eval(demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    assert main(["track", str(demo_seq), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| DemoRow | 60 |" in printed
    rows = read_results(out / "DemoRow.txt")
    assert rows.shape[0] > 100
    assert rows[:, 1].min() == 1  # ids start at 1
    assert main(["eval", "--gt", str(demo_seq), "--results", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    combined = report["combined"]
    assert combined["mota"] > 0.7
    assert combined["idf1"] > 0.8
    assert abs(combined["count_error"]) <= 0.25


@pytest.mark.parametrize("preset", ["paper", "default"])
@pytest.mark.parametrize("cmc", ["lk-affine", "orb-homography", "none"])
@pytest.mark.slow
def test_track_presets_and_cmc(demo_seq: Path, tmp_path: Path, preset: str, cmc: str) -> None:
    assert main(["track", str(demo_seq), "--out", str(tmp_path), "--preset", preset, "--cmc", cmc,
                 "--no-progress"]) == 0
    assert (tmp_path / "DemoRow.txt").stat().st_size > 0


@pytest.mark.slow
def test_camera_motion_beats_a_static_camera(demo_seq: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    scores = {}
    for cmc in ("lk-affine", "none"):
        out = tmp_path / cmc
        main(["track", str(demo_seq), "--out", str(out), "--preset", "paper", "--cmc", cmc, "--no-progress"])
        capsys.readouterr()
        main(["eval", "--gt", str(demo_seq), "--results", str(out), "--json"])
        scores[cmc] = json.loads(capsys.readouterr().out)["combined"]["idf1"]
    assert scores["lk-affine"] > scores["none"]


@pytest.mark.slow
def test_folder_of_sequences(demo_seq: Path, tmp_path: Path) -> None:
    root = tmp_path / "root"
    root.mkdir()
    (root / "DemoRow").symlink_to(demo_seq, target_is_directory=True)
    assert main(["track", str(root), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert (tmp_path / "o" / "DemoRow.txt").is_file()


def test_missing_sequence_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["track", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "nope" in err and "seqinfo.ini" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["track", "x", "--out", "o", "--cmc", "sift"],
        ["track", "x", "--out", "o", "--preset", "fast"],
        ["track", "x"],
        ["eval", "--gt", "g"],
        ["frobnicate"],
    ],
    ids=["unknown-cmc", "unknown-preset", "missing-out", "missing-results", "unknown-command"],
)
def test_wrong_flags_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_min_score_out_of_range(demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["track", str(demo_seq), "--out", str(tmp_path), "--min-score", "3"]) == 2
    assert "--min-score" in capsys.readouterr().err


def test_corrupt_frame_is_skipped_and_named(demo_seq: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    seq = tmp_path / "DemoRow"
    shutil.copytree(demo_seq, seq)
    bad = seq / "img1" / "000010.jpg"
    data = bad.read_bytes()
    bad.write_bytes(data[:20] + b"\x00" * 200)  # header kept, the rest garbage
    before = {p.name: p.read_bytes() for p in (seq / "img1").iterdir()}
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "| DemoRow | 60 |" in captured.out
    assert "| 1 |" in captured.out.splitlines()[2]  # one skipped frame in the table row
    rows = read_results(tmp_path / "o" / "DemoRow.txt")
    assert set(np.unique(rows[:, 0]).astype(int)) >= {9, 10, 11}  # the frame still has (coasting) tracks
    assert {p.name: p.read_bytes() for p in (seq / "img1").iterdir()} == before  # input untouched
    assert cv2.imread(str(bad)) is None


@pytest.mark.slow
def test_demo_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from agrisort_logs.demo import scene as demo  # render_demo makes its default DemoSpec there

    small = demo.DemoSpec(frames=40, width=480, height=270, bunches=8)
    monkeypatch.setattr(demo, "DemoSpec", lambda: small)
    assert main(["demo", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "COMBINED" in out and "HOTA" in out
    assert (tmp_path / "results" / "DemoRow.txt").is_file()


@pytest.mark.slow
def test_track_drops_nan_detections_with_a_warning(
    demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    seq = tmp_path / "DemoRow"
    shutil.copytree(demo_seq, seq)
    det = seq / "det" / "det.txt"
    lines = det.read_text(encoding="utf-8").splitlines()
    n = len(lines)
    lines[4] = "5,-1,nan,nan,nan,nan,nan,-1,-1,-1"
    lines.append("7,-1,10,10,0,30,0.9,-1,-1,-1")
    det.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING):
        assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert "| DemoRow | 60 |" in capsys.readouterr().out
    warned = [r.getMessage() for r in caplog.records if "det.txt" in r.getMessage()]
    assert len(warned) == 1
    assert warned[0].startswith(f"{det}: 2 of {n + 1} detections dropped")
    assert f"lines 5, {n + 1}" in warned[0]
    assert read_results(tmp_path / "o" / "DemoRow.txt").shape[0] > 100


def test_track_prints_no_decoder_line_for_corrupt_frames(
    demo_seq: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """A frame with 3000 bytes zeroed in the middle and one cut short: skipped and counted in the table,
    and no libjpeg or OpenCV line on stderr."""
    seq = tmp_path / "DemoRow"
    shutil.copytree(demo_seq, seq)
    zeroed, cut = seq / "img1" / "000012.jpg", seq / "img1" / "000033.jpg"
    data = zeroed.read_bytes()
    zeroed.write_bytes(data[: len(data) // 2] + bytes(3000) + data[len(data) // 2 + 3000 :])
    cut.write_bytes(cut.read_bytes()[: len(cut.read_bytes()) * 6 // 10])
    assert main(["track", str(seq), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    out, err = capfd.readouterr()
    cells = [c.strip() for c in out.splitlines()[2].strip("|").split("|")]
    assert cells[5] == "2"  # two skipped frames in the table row
    assert not [line for line in err.splitlines() if "JPEG" in line or "WARN:" in line], err


def _gt_copy(demo_seq: Path, tmp_path: Path) -> Path:
    gt = tmp_path / "gt" / "DemoRow"
    shutil.copytree(demo_seq, gt)
    return gt


def _replace_line(path: Path, index: int, column: int, value: str) -> str:
    lines = path.read_text(encoding="utf-8").splitlines()
    fields = lines[index].split(",")
    fields[column] = value
    lines[index] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return lines[index]


@pytest.mark.parametrize("where", ["gt", "results"])
def test_eval_nan_is_a_one_line_error_naming_file_and_line(
    demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    gt = _gt_copy(demo_seq, tmp_path)
    results = tmp_path / "res"
    assert main(["track", str(demo_seq), "--out", str(results), "--no-progress"]) == 0
    capsys.readouterr()
    bad = gt / "gt" / "gt.txt" if where == "gt" else results / "DemoRow.txt"
    _replace_line(bad, 6, 4, "nan")
    assert main(["eval", "--gt", str(gt.parent), "--results", str(results)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip()
    assert err.count("\n") == 0
    assert f"{bad} line 7 has w nan" in err


def test_eval_on_an_empty_results_folder_is_an_error(
    demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "res").mkdir()
    assert main(["eval", "--gt", str(demo_seq), "--results", str(tmp_path / "res")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip()
    assert err.count("\n") == 0
    assert "no results" in err and "DemoRow" in err and str(tmp_path / "res") in err
