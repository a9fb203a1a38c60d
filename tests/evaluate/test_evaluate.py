"""Tests for agrisort_logs.evaluate (TrackEval-based scoring of MOT results)."""

from __future__ import annotations

import json
import logging
import re
import shutil
import sys
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import pytest
from trackeval.utils import TrackEvalException

from agrisort_logs.errors import AgrisortLogsError, EvaluationError
from agrisort_logs.evaluate import EvalReport, SequenceScores, evaluate, find_gt_sequences

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
MOTMETRICS_REF = SHARED / "reference" / "motmetrics"

Box = tuple[int, int, float, float, float, float]  # frame, id, x, y, w, h

N_FRAMES = 10


def two_objects(n_frames: int = N_FRAMES) -> list[Box]:
    """Two well separated objects (ids 1 and 2) moving right, present in every frame."""
    rows: list[Box] = []
    for frame in range(1, n_frames + 1):
        rows.append((frame, 1, 10.0 + 5 * frame, 20.0, 50.0, 80.0))
        rows.append((frame, 2, 400.0 + 5 * frame, 30.0, 60.0, 90.0))
    return rows


def gt_line(row: Box, conf: float = 1, cls: int = -1, columns: int = 10) -> str:
    frame, track_id, x, y, w, h = row
    base = f"{frame},{track_id},{x},{y},{w},{h},{conf},{cls},-1"
    return base + (",-1" if columns == 10 else "")


def result_line(row: Box, score: float = 1.0) -> str:
    frame, track_id, x, y, w, h = row
    return f"{frame},{track_id},{x},{y},{w},{h},{score},-1,-1,-1"


def write_lines(path: Path, lines: Iterable[str]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    return path


def write_gt(seq_dir: Path, rows: Iterable[Box], *, motchallenge: bool = False) -> Path:
    """Write gt in py-motmetrics layout (seq/gt.txt, 10 columns) or MOTChallenge (seq/gt/gt.txt, 9)."""
    if motchallenge:
        return write_lines(seq_dir / "gt" / "gt.txt", (gt_line(r, cls=1, columns=9) for r in rows))
    return write_lines(seq_dir / "gt.txt", (gt_line(r) for r in rows))


def write_results(results_dir: Path, seq: str, rows: Iterable[Box]) -> Path:
    return write_lines(results_dir / f"{seq}.txt", (result_line(r) for r in rows))


@pytest.fixture
def layout(tmp_path: Path) -> tuple[Path, Path]:
    """A gt root with one sequence "seqA" (two objects) and an empty results folder."""
    gt_root = tmp_path / "gt"
    write_gt(gt_root / "seqA", two_objects())
    results = tmp_path / "results"
    results.mkdir()
    return gt_root, results


def only(report: EvalReport) -> SequenceScores:
    assert len(report.sequences) == 1
    return report.sequences[0]


# --- reference values (py-motmetrics test data) -------------------------------------------------


@pytest.mark.skipif(
    not MOTMETRICS_REF.is_dir(), reason=f"shared reference data not found at {MOTMETRICS_REF}"
)
def test_reproduces_motmetrics_reference_values(tmp_path: Path) -> None:
    for seq in ("TUD-Campus", "TUD-Stadtmitte"):
        shutil.copyfile(MOTMETRICS_REF / seq / "test.txt", tmp_path / f"{seq}.txt")

    report = evaluate(MOTMETRICS_REF, tmp_path)

    by_name = {s.name: s for s in report.sequences}
    assert list(by_name) == ["TUD-Campus", "TUD-Stadtmitte"]
    expected = {
        "TUD-Campus": (0.526462, 0.557659, 0.391397, 13, 150, 7, 1, 1),
        "TUD-Stadtmitte": (0.564014, 0.644619, 0.397849, 45, 452, 7, 5, 1),
    }
    for name, (mota, idf1, hota, fp, fn, ids, mt, ml) in expected.items():
        s = by_name[name]
        assert s.mota == pytest.approx(mota, abs=1e-6)
        assert s.idf1 == pytest.approx(idf1, abs=1e-6)
        assert s.hota == pytest.approx(hota, abs=1e-6)
        assert (s.fp, s.fn, s.ids, s.mt, s.ml) == (fp, fn, ids, mt, ml)
    c = report.combined
    assert c.mota == pytest.approx(0.555116, abs=1e-6)
    assert c.idf1 == pytest.approx(0.624296, abs=1e-6)
    assert c.hota == pytest.approx(0.399957, abs=1e-6)
    assert (c.fp, c.fn, c.ids) == (13 + 45, 150 + 452, 7 + 7)
    assert c.gt_ids == sum(s.gt_ids for s in report.sequences)
    assert c.track_ids == sum(s.track_ids for s in report.sequences)
    assert c.count_error == pytest.approx((c.track_ids - c.gt_ids) / c.gt_ids)


# --- synthetic data ---------------------------------------------------------------------------------


def test_perfect_tracker(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects())

    s = only(evaluate(gt_root, results))

    assert s.name == "seqA"
    assert s.mota == pytest.approx(1.0)
    assert s.idf1 == pytest.approx(1.0)
    assert s.hota == pytest.approx(1.0)
    assert (s.fp, s.fn, s.ids, s.mt, s.ml) == (0, 0, 0, 2, 0)
    assert (s.gt_ids, s.track_ids) == (2, 2)
    assert s.count_error == 0.0


def test_motchallenge_layout_with_nine_columns(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    write_gt(gt_root / "seqA", two_objects(), motchallenge=True)
    results = tmp_path / "results"
    write_results(results, "seqA", two_objects())

    s = only(evaluate(gt_root, results))

    assert s.mota == pytest.approx(1.0)
    assert (s.fp, s.fn, s.gt_ids) == (0, 0, 2)


def test_swapping_ids_halfway_counts_id_switches(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    swapped = [(f, 3 - i if f > N_FRAMES // 2 else i, x, y, w, h) for f, i, x, y, w, h in two_objects()]
    write_results(results, "seqA", swapped)

    s = only(evaluate(gt_root, results))

    assert s.ids > 0
    assert s.idf1 < 1.0
    assert s.mota < 1.0
    assert (s.fp, s.fn) == (0, 0)
    assert s.count_error == 0.0


def test_extra_tracker_id_gives_positive_count_error(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    rows = two_objects()
    rows += [(f, 7, 900.0, 500.0, 40.0, 40.0) for f in range(1, 4)]  # a spurious track
    write_results(results, "seqA", rows)

    s = only(evaluate(gt_root, results))

    assert s.track_ids == 3
    assert s.gt_ids == 2
    assert s.count_error == pytest.approx(0.5)
    assert s.fp == 3
    assert s.count_error > 0


def test_missing_result_file_counts_all_false_negatives(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_gt(gt_root / "seqB", two_objects())
    write_results(results, "seqB", two_objects())  # seqA has no result file

    s = evaluate(gt_root, results).sequences[0]

    assert s.name == "seqA"
    assert s.fn == 2 * N_FRAMES
    assert (s.fp, s.ids, s.mt, s.ml) == (0, 0, 0, 2)
    assert s.mota == 0.0
    assert s.idf1 == 0.0
    assert s.track_ids == 0
    assert s.count_error == -1.0


def test_missing_result_for_one_of_two_sequences(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    write_gt(gt_root / "seqA", two_objects())
    write_gt(gt_root / "seqB", two_objects(5))
    results = tmp_path / "results"
    write_results(results, "seqA", two_objects())

    report = evaluate(gt_root, results)

    a, b = report.sequences
    assert (a.name, a.fn, b.name, b.fn) == ("seqA", 0, "seqB", 10)
    assert report.combined.fn == 10
    assert report.combined.gt_ids == 4
    assert report.combined.track_ids == 2
    assert report.combined.mota == pytest.approx(20 / 30)


def test_missing_results_are_named_in_a_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    gt_root = tmp_path / "gt"
    for name in ("seqA", "seqB", "seqC"):
        write_gt(gt_root / name, two_objects())
    results = tmp_path / "results"
    write_results(results, "seqB", two_objects())

    with caplog.at_level(logging.WARNING):
        report = evaluate(gt_root, results)

    assert [(s.name, s.fn) for s in report.sequences] == [("seqA", 20), ("seqB", 0), ("seqC", 20)]
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warned == [f"{results} has no results for seqA, seqC; scored as empty (every ground-truth box "
                      "a false negative)"]


def test_no_result_for_any_sequence_raises(tmp_path: Path) -> None:
    """An empty results folder (or one with only other files) is the wrong folder, not a 0 % score."""
    gt_root = tmp_path / "gt"
    for name in ("seqA", "seqB"):
        write_gt(gt_root / name, two_objects())
    results = tmp_path / "results"
    results.mkdir()
    (results / "notes.md").write_text("not results\n", encoding="utf-8")
    with pytest.raises(EvaluationError) as info:
        evaluate(gt_root, results)
    message = str(info.value)
    assert message.startswith(f"no results in {results} for seqA, seqB: expected <sequence>.txt files")
    assert "\n" not in message
    write_results(results, "seqA", two_objects())
    with pytest.raises(EvaluationError, match=r"for seqB: "):
        evaluate(gt_root, results, sequences=["seqB"])  # seqA's results are not the ones asked for


def test_nan_in_gt_or_results_raises_naming_file_and_line(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    result_file = write_lines(results / "seqA.txt", [*map(result_line, two_objects()[:3]),
                                                     "2,2,nan,30,60,90,1,-1,-1,-1"])
    with pytest.raises(EvaluationError, match=re.escape(f"result file {result_file} line 4 has x nan")):
        evaluate(gt_root, results)
    write_results(results, "seqA", two_objects())
    gt_file = gt_root / "seqA" / "gt.txt"
    gt_file.write_text(gt_file.read_text(encoding="utf-8") + "11,1,10,20,inf,80,1,-1,-1,-1\n", "utf-8")
    with pytest.raises(EvaluationError, match=re.escape(f"ground truth file {gt_file} line 21 has w inf")):
        evaluate(gt_root, results)


def test_result_without_gt_raises(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects())
    write_results(results, "unknown_seq", two_objects())

    with pytest.raises(EvaluationError, match=r"unknown_seq\.txt"):
        evaluate(gt_root, results)


def test_evaluation_error_is_an_agrisort_logs_error() -> None:
    assert issubclass(EvaluationError, AgrisortLogsError)


def test_gt_class_column_is_ignored_and_conf_zero_rows_dropped(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    lines = []
    for frame in range(1, N_FRAMES + 1):
        lines.append(gt_line((frame, 1, 10.0, 10.0, 50.0, 50.0), conf=1, cls=7))  # "distractor" class
        lines.append(gt_line((frame, 2, 200.0, 10.0, 50.0, 50.0), conf=0.5, cls=3))  # fractional conf
        lines.append(gt_line((frame, 3, 400.0, 10.0, 50.0, 50.0), conf=0, cls=1))  # ignored row
    write_lines(gt_root / "seqA" / "gt.txt", lines)
    results = tmp_path / "results"
    tracked = [
        (f, i, x, 10.0, 50.0, 50.0) for f in range(1, N_FRAMES + 1) for i, x in ((5, 10.0), (6, 200.0))
    ]
    write_results(results, "seqA", tracked)

    s = only(evaluate(gt_root, results))

    assert s.gt_ids == 2
    assert (s.fp, s.fn) == (0, 0)
    assert s.mota == pytest.approx(1.0)


def test_iou_threshold_is_passed_to_clear_and_identity(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    # Same size boxes shifted by 20 % of their width: IoU = (50 - 10) / (50 + 10) = 0.667.
    shifted = [(f, i, x + 10.0, y, w, h) for f, i, x, y, w, h in two_objects() if i == 1]
    write_results(results, "seqA", shifted)

    loose = only(evaluate(gt_root, results, iou_threshold=0.5))
    strict = only(evaluate(gt_root, results, iou_threshold=0.7))

    assert (loose.fp, loose.fn) == (0, N_FRAMES)
    assert (strict.fp, strict.fn) == (N_FRAMES, 2 * N_FRAMES)
    assert loose.idf1 > strict.idf1 == 0.0
    assert loose.hota == pytest.approx(strict.hota)  # HOTA uses its own thresholds


@pytest.mark.parametrize("threshold", [0.0, -0.1, 1.5])
def test_invalid_iou_threshold_raises(layout: tuple[Path, Path], threshold: float) -> None:
    gt_root, results = layout
    with pytest.raises(EvaluationError, match="iou_threshold"):
        evaluate(gt_root, results, iou_threshold=threshold)


def test_sequences_argument_selects_and_validates(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    write_gt(gt_root / "seqA", two_objects())
    write_gt(gt_root / "seqB", two_objects())
    results = tmp_path / "results"
    write_results(results, "seqA", two_objects())
    write_results(results, "seqB", two_objects())

    report = evaluate(gt_root, results, sequences=["seqB"])
    assert [s.name for s in report.sequences] == ["seqB"]
    assert report.combined.gt_ids == 2

    with pytest.raises(EvaluationError, match="seqC"):
        evaluate(gt_root, results, sequences=["seqC"])
    with pytest.raises(EvaluationError, match="empty"):
        evaluate(gt_root, results, sequences=[])


def test_real_seqinfo_is_used(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects())
    ini = gt_root / "seqA" / "seqinfo.ini"

    ini.write_text("[Sequence]\nname=seqA\nseqLength=50\n", encoding="utf-8")
    assert only(evaluate(gt_root, results)).mota == pytest.approx(1.0)

    ini.write_text("[Sequence]\nname=seqA\nseqLength=5\n", encoding="utf-8")
    with pytest.raises(EvaluationError, match="seqLength"):
        evaluate(gt_root, results)

    ini.write_text("[Sequence]\nname=seqA\nseqLength=4000000000\n", encoding="utf-8")  # not allocated
    with pytest.raises(EvaluationError, match=r"seqLength=4000000000; give the number of frames"):
        evaluate(gt_root, results)


def test_trackeval_errors_are_reraised_as_evaluation_error(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    rows = [*two_objects(), (1, 1, 600.0, 300.0, 10.0, 10.0)]  # id 1 twice in frame 1
    write_results(results, "seqA", rows)

    with pytest.raises(EvaluationError) as excinfo:
        evaluate(gt_root, results)
    assert isinstance(excinfo.value.__cause__, TrackEvalException)
    assert "\n" not in str(excinfo.value)


def test_without_trackeval_the_error_names_the_install_line(
    layout: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects())
    monkeypatch.setitem(sys.modules, "trackeval", None)  # import trackeval raises ImportError
    with pytest.raises(EvaluationError, match=r"pip install --no-deps trackeval==1\.3\.0$") as excinfo:
        evaluate(gt_root, results)
    assert isinstance(excinfo.value.__cause__, ImportError)


def test_malformed_rows_raise(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_lines(results / "seqA.txt", ["1,1,10,20,50"])
    with pytest.raises(EvaluationError, match="columns"):
        evaluate(gt_root, results)
    write_lines(results / "seqA.txt", ["0,1,10,20,50,80,1,-1,-1,-1"])
    with pytest.raises(EvaluationError, match="frame"):
        evaluate(gt_root, results)
    write_lines(results / "seqA.txt", ["1,-1,10,20,50,80,1,-1,-1,-1"])
    with pytest.raises(EvaluationError, match="id"):
        evaluate(gt_root, results)


def test_gt_without_scored_rows_raises(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    write_lines(gt_root / "seqA" / "gt.txt", [gt_line((1, 1, 0.0, 0.0, 5.0, 5.0), conf=0)])
    results = tmp_path / "results"
    results.mkdir()
    with pytest.raises(EvaluationError, match="conf"):
        evaluate(gt_root, results)


def test_missing_folders_raise(tmp_path: Path) -> None:
    gt_root = tmp_path / "gt"
    write_gt(gt_root / "seqA", two_objects())
    with pytest.raises(EvaluationError, match="results folder"):
        evaluate(gt_root, tmp_path / "nope")
    with pytest.raises(EvaluationError, match="ground-truth folder"):
        evaluate(tmp_path / "nope", tmp_path)


def test_trackeval_prints_nothing(layout: tuple[Path, Path], capfd: pytest.CaptureFixture[str]) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects())
    evaluate(gt_root, results)
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")


# --- find_gt_sequences ------------------------------------------------------------------------------


def test_find_gt_sequences_both_layouts(tmp_path: Path) -> None:
    root = tmp_path / "gt"
    mot = write_gt(root / "MOT-01", two_objects(), motchallenge=True)
    pymm = write_gt(root / "TUD-Campus", two_objects())
    (root / "seqmaps").mkdir()  # no gt inside: ignored
    (root / "notes.txt").write_text("not a sequence", encoding="utf-8")

    assert find_gt_sequences(root) == {"MOT-01": mot, "TUD-Campus": pymm}
    # a single sequence folder, in either layout
    assert find_gt_sequences(root / "MOT-01") == {"MOT-01": mot}
    assert find_gt_sequences(root / "TUD-Campus") == {"TUD-Campus": pymm}


def test_find_gt_sequences_errors(tmp_path: Path) -> None:
    with pytest.raises(EvaluationError):
        find_gt_sequences(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(EvaluationError, match=r"gt\.txt"):
        find_gt_sequences(tmp_path / "empty")


# --- report formatting ------------------------------------------------------------------------------


def test_to_json_round_trips(layout: tuple[Path, Path]) -> None:
    gt_root, results = layout
    write_results(results, "seqA", two_objects()[:-3])
    report = evaluate(gt_root, results)

    data = json.loads(report.to_json())

    assert data == {
        "sequences": [s.as_dict() for s in report.sequences],
        "combined": report.combined.as_dict(),
    }
    rebuilt = EvalReport(
        sequences=[SequenceScores(**d) for d in data["sequences"]],
        combined=SequenceScores(**data["combined"]),
    )
    assert rebuilt == report


def test_as_dict_has_every_field() -> None:
    s = SequenceScores("x", 0.5, 0.25, 0.125, 1, 2, 3, 4, 5, 6, 9, 0.5)
    assert s.as_dict() == {
        "name": "x",
        "mota": 0.5,
        "idf1": 0.25,
        "hota": 0.125,
        "fp": 1,
        "fn": 2,
        "ids": 3,
        "mt": 4,
        "ml": 5,
        "gt_ids": 6,
        "track_ids": 9,
        "count_error": 0.5,
    }


def test_to_markdown_table() -> None:
    seq = SequenceScores("seqA", 0.52646, 0.5, 1.0, 13, 150, 7, 1, 1, 8, 13, 0.625)
    report = EvalReport(sequences=[seq], combined=replace(seq, name="COMBINED"))

    lines = report.to_markdown().splitlines()

    assert lines[0] == (
        "| sequence | MOTA | IDF1 | HOTA | FP | FN | IDs | MT | ML | GT ids | track ids | count error |"
    )
    assert lines[1].count("---") == 12
    assert lines[2] == "| seqA | 52.65% | 50.00% | 100.00% | 13 | 150 | 7 | 1 | 1 | 8 | 13 | +62.50% |"
    assert lines[3].startswith("| COMBINED | 52.65% |")
    assert len(lines) == 4
