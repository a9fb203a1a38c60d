"""Tests for agrisort_logs.mot.parse_mot_rows, the one parser of MOT text rows (det.txt, gt.txt, results)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.mot import MOT_COLUMNS, MotDialect, MotFormatError, parse_mot_rows


@dataclass(frozen=True)
class Good:
    dialect: MotDialect
    text: str
    values: list[list[float]]
    lines: list[int]
    fields: list[str]  # of the first row


ROW = [1.0, -1.0, 5.0, 6.0, 7.0, 8.0, 0.9]
ROW2 = [2.0, 3.0, 1.5, 2.5, 10.0, 12.0, 0.25]
FIELDS = ["1", "-1", "5", "6", "7", "8", "0.9"]  # of ROW

GOOD = {
    "comma": Good("comma", "1,-1,5,6,7,8,0.9\n", [ROW], [1], ["1", "-1", "5", "6", "7", "8", "0.9"]),
    "comma-ten-columns": Good(
        "comma",
        "1,-1,5,6,7,8,0.9,-1,-1,-1\n",
        [ROW],
        [1],
        ["1", "-1", "5", "6", "7", "8", "0.9", *["-1"] * 3],
    ),
    "comma-no-final-newline": Good("comma", "1,-1,5,6,7,8,0.9", [ROW], [1], FIELDS),
    "comma-trailing-comma": Good("comma", "1,-1,5,6,7,8,0.9,\n", [ROW], [1], [*FIELDS, ""]),
    "comma-spaces-around-numbers": Good(
        "comma", " 1 , -1 ,5,6,7,8, 0.9 \n", [ROW], [1], [" 1 ", " -1 ", "5", "6", "7", "8", " 0.9 "]
    ),
    "comma-blank-lines": Good(
        "comma",
        "\n1,-1,5,6,7,8,0.9\n\n\n2,3,1.5,2.5,10,12,0.25\n",
        [ROW, ROW2],
        [2, 5],
        FIELDS,
    ),
    "comma-crlf": Good(
        "comma",
        "1,-1,5,6,7,8,0.9\r\n2,3,1.5,2.5,10,12,0.25\r\n",
        [ROW, ROW2],
        [1, 2],
        FIELDS,
    ),
    "comma-comments": Good(
        "comma",
        "# frame,id,...\n1,-1,5,6,7,8,0.9 # first\n",
        [ROW],
        [2],
        ["1", "-1", "5", "6", "7", "8", "0.9 "],
    ),
    "comma-ragged-extra-columns": Good(
        "comma",
        "1,-1,5,6,7,8,0.9\n2,3,1.5,2.5,10,12,0.25,x,y\n",
        [ROW, ROW2],
        [1, 2],
        FIELDS,
    ),
    "comma-empty-file": Good("comma", "", [], [], []),
    "whitespace": Good("comma-or-space", "1 -1 5\t6 7 8 0.9\n", [ROW], [1], FIELDS),
    "whitespace-and-commas": Good("comma-or-space", "  1, -1 ,5,,6\t7 8, 0.9,,  \n", [ROW], [1], FIELDS),
    "whitespace-trailing-comma": Good("comma-or-space", "1,-1,5,6,7,8,0.9,\n", [ROW], [1], FIELDS),
    "whitespace-blank-lines": Good(
        "comma-or-space",
        "\n   \n1,-1,5,6,7,8,0.9\n\t\n2 3 1.5 2.5 10 12 0.25\n",
        [ROW, ROW2],
        [3, 5],
        FIELDS,
    ),
    "whitespace-empty-file": Good("comma-or-space", "\n\n", [], [], []),
}


@pytest.mark.parametrize("name", list(GOOD), ids=list(GOOD))
def test_parses(tmp_path: Path, name: str) -> None:
    case = GOOD[name]
    path = tmp_path / "rows.txt"
    path.write_bytes(case.text.encode("utf-8"))
    rows = parse_mot_rows(path, case.dialect)
    assert rows.values.shape == (len(case.values), MOT_COLUMNS)
    assert rows.values.dtype == np.float64
    np.testing.assert_array_equal(rows.values, np.array(case.values).reshape(-1, MOT_COLUMNS))
    assert rows.line_numbers.tolist() == case.lines
    assert len(rows.texts) == len(case.values)
    if case.values:
        assert rows.fields(0) == case.fields


@dataclass(frozen=True)
class Bad:
    dialect: MotDialect
    text: str
    line: int
    columns: int | None  # None: a non-numeric value
    rows_before: int


BAD = {
    "comma-too-few-columns": Bad("comma", "1,-1,5,6,7,8\n", 1, 6, 0),
    "comma-too-few-columns-later": Bad("comma", "1,-1,5,6,7,8,0.9\n\n2,-1,5\n", 3, 3, 1),
    "comma-non-numeric": Bad("comma", "1,-1,five,6,7,8,0.9,-1,-1,-1\n", 1, None, 0),
    "comma-non-numeric-later": Bad(
        "comma", "1,-1,5,6,7,8,0.9\n1,-1,5,6,7,8,0.9\n1,-1,5,x,7,8,0.9\n", 3, None, 2
    ),
    "comma-empty-field": Bad("comma", "1,,5,6,7,8,0.9,1\n", 1, None, 0),
    "comma-whitespace-separated": Bad("comma", "1 -1 5 6 7 8 0.9\n", 1, 1, 0),
    "comma-whitespace-only-line": Bad("comma", "1,-1,5,6,7,8,0.9\n   \n", 2, 1, 1),
    "comma-first-error-wins": Bad("comma", "1,-1,x,6,7,8,0.9\n1,-1,5\n", 1, None, 0),
    "whitespace-too-few-columns": Bad("comma-or-space", "1 -1 5 6 7 8\n", 1, 6, 0),
    "whitespace-non-numeric": Bad("comma-or-space", "\n1 -1 5 6 7 8 0.9\n1 -1 5 6 7 8 high\n", 3, None, 1),
    "whitespace-leading-comma": Bad("comma-or-space", ",1,-1,5,6,7,8,0.9\n", 1, None, 0),
    "whitespace-comment-is-not-a-number": Bad("comma-or-space", "# a comment line\n", 1, 4, 0),
    # strip() runs before the trailing commas go, so " ,," leaves an empty eighth field: still accepted
    # (the eighth is not converted), but an empty seventh is not a number
    "whitespace-empty-field-before-trailing-commas": Bad("comma-or-space", "1 -1 5 6 7 8 ,,\n", 1, None, 0),
    "whitespace-short-line-before-bad-number": Bad("comma-or-space", "1 2 3\n1 -1 x 6 7 8 0.9\n", 1, 3, 0),
}


@pytest.mark.parametrize("name", list(BAD), ids=list(BAD))
def test_rejects(tmp_path: Path, name: str) -> None:
    case = BAD[name]
    path = tmp_path / "rows.txt"
    path.write_text(case.text, encoding="utf-8")
    with pytest.raises(MotFormatError) as info:
        parse_mot_rows(path, case.dialect)
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.line, err.columns) == (case.line, case.columns)
    assert err.before.values.shape == (case.rows_before, MOT_COLUMNS)
    assert len(err.before.line_numbers) == len(err.before.texts) == case.rows_before
    assert str(err)  # numpy's description of the problem


def test_comma_dialect_is_the_default_and_keeps_numpy_numbers(tmp_path: Path) -> None:
    path = tmp_path / "det.txt"
    path.write_text("1,-1,0.1,1e3,-2.5,.5,nan\n", encoding="utf-8")
    rows = parse_mot_rows(path)
    np.testing.assert_array_equal(rows.values, [[1, -1, 0.1, 1000.0, -2.5, 0.5, np.nan]])


def test_big_file_reports_the_right_line(tmp_path: Path) -> None:
    good = "1,-1,5,6,7,8,0.9\n"
    path = tmp_path / "det.txt"
    path.write_text(good * 5000 + "2,-1,5,6,7,8,?\n" + good * 10, encoding="utf-8")
    with pytest.raises(MotFormatError) as info:
        parse_mot_rows(path)
    assert info.value.line == 5001
    assert info.value.columns is None
    assert len(info.value.before.values) == 5000


def test_missing_and_undecodable_files_raise_os_and_unicode_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        parse_mot_rows(tmp_path / "nope.txt")
    path = tmp_path / "latin1.txt"
    path.write_bytes(b"1,-1,5,6,7,8,0.9 # caf\xe9\n")
    with pytest.raises(UnicodeDecodeError):
        parse_mot_rows(path)
