"""Tests for agrisort_logs.evaluate.staging: reading and checking gt/result files, first bad line first."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from agrisort_logs.errors import EvaluationError
from agrisort_logs.evaluate.staging import read_mot_file

GOOD = "1,1,10,20,50,80,1,-1,-1,-1"

# text -> the end of the message after "result file <path> line "
MALFORMED = {
    "too-few-columns": ("1,1,10,20,50", "1 has 5 columns; MOT rows need at least frame,id,x,y,w,h,conf"),
    "non-numeric": (
        f"{GOOD}\n1,1,x,20,50,80,1",
        "2 has a non-numeric value in its first 7 columns; fix the row",
    ),
    "frame-zero": ("\n\n0,1,10,20,50,80,1", "3 has frame 0; frames must be whole numbers from 1 to 10000000"),
    "fractional-frame": (
        "1.50 1 10 20 50 80 1",
        "1 has frame 1.50; frames must be whole numbers from 1 to 10000000",
    ),
    "negative-id": (
        f"{GOOD}\n1,-1,10,20,50,80,1",
        "2 has id -1; ids must be whole numbers from 0 to 2147483647 (is this a detection file?)",
    ),
    "bad-frame-before-short-line": (
        f"{GOOD}\n0,1,10,20,50,80,1\n1,1,1",
        "2 has frame 0; frames must be whole numbers from 1 to 10000000",
    ),
    "short-line-before-bad-id": (
        "1,1,1\n1,-1,10,20,50,80,1",
        "1 has 3 columns; MOT rows need at least frame,id,x,y,w,h,conf",
    ),
    "bad-id-before-non-numeric": (
        "1,-3,10,20,50,80,1\n1,1,x,20,50,80,1",
        "1 has id -3; ids must be whole numbers from 0 to 2147483647 (is this a detection file?)",
    ),
    "frame-of-a-trillion": (
        f"{GOOD}\n1000000000000,2,10,20,50,80,1",
        "2 has frame 1000000000000; frames must be whole numbers from 1 to 10000000",
    ),
    "id-of-1e20": (
        f"{GOOD}\n1,100000000000000000000,10,20,50,80,1",
        "2 has id 100000000000000000000; ids must be whole numbers from 0 to 2147483647",
    ),
    "nan-x": (f"{GOOD}\n1,2,nan,20,50,80,1", "2 has x nan, not a finite number; fix the row"),
    "inf-h": (f"{GOOD}\n\n1,2,10,20,50,inf,1", "3 has h inf, not a finite number; fix the row"),
    "nan-conf": ("1 1 10 20 50 80 NaN", "1 has conf NaN, not a finite number; fix the row"),
    "minus-inf-w": (f"{GOOD}\n1,2,10,20,-inf,80,1", "2 has w -inf, not a finite number; fix the row"),
    "nan-before-bad-frame": (
        "1,1,10,nan,50,80,1\n0,1,10,20,50,80,1",
        "1 has y nan, not a finite number; fix the row",
    ),
    "nan-before-short-line": (
        f"{GOOD}\n1,1,10,20,nan,80,1\n1,1,1",
        "2 has w nan, not a finite number; fix the row",
    ),
}


@pytest.mark.parametrize("name", list(MALFORMED), ids=list(MALFORMED))
def test_first_bad_line_is_reported(tmp_path: Path, name: str) -> None:
    text, tail = MALFORMED[name]
    path = tmp_path / "seqA.txt"
    path.write_text(text + "\n", encoding="utf-8")
    with pytest.raises(EvaluationError, match=re.escape(f"result file {path} line {tail}")):
        read_mot_file(path, "result")


def test_rows_keep_their_text_for_staging(tmp_path: Path) -> None:
    path = tmp_path / "gt.txt"
    path.write_text("1 2 10.50 20 50 80 0.5 1 1\n", encoding="utf-8")
    rows = read_mot_file(path, "ground truth")
    assert rows.fields(0) == ["1", "2", "10.50", "20", "50", "80", "0.5", "1", "1"]
    assert rows.values[0].tolist() == [1, 2, 10.5, 20, 50, 80, 0.5]


def test_unreadable_file(tmp_path: Path) -> None:
    path = tmp_path / "gt.txt"
    path.write_bytes(b"\xff\xfe1,1,10,20,50,80,1\n")
    with pytest.raises(EvaluationError, match=re.escape(f"cannot read ground truth file {path}: ")):
        read_mot_file(path, "ground truth")
