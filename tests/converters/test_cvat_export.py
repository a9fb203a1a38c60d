"""converters.cvatexport: a MOT ground truth as CVAT's "MOT 1.1" zip, read back by cvat_to_mot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from converters.cvat import cvat_to_mot
from converters.cvatexport import write_cvat_export
from converters.errors import ConversionError

GT = "1,1,10,20,30,40,1,1,1.0\n1,2,50,60,20,20,1,1,0.5\n2,1,12,21,30,40,1,1,1.0\n"


def test_round_trip_through_cvat_to_mot(tmp_path: Path) -> None:
    (tmp_path / "gt.txt").write_text(GT, encoding="utf-8")
    assert write_cvat_export(tmp_path / "gt.txt", tmp_path / "labels" / "export.zip") == 3
    back = cvat_to_mot(tmp_path / "labels" / "export.zip", tmp_path / "Row", label="grape bunch")
    assert (back.rows, back.tracks, back.labels, back.untracked) == (3, 2, ["grape bunch"], 0)
    got = np.loadtxt(back.sequence / "gt" / "gt.txt", delimiter=",", ndmin=2)
    want = np.loadtxt(tmp_path / "gt.txt", delimiter=",", ndmin=2)
    np.testing.assert_array_equal(got[:, :6], want[:, :6])


def test_a_short_row_is_named(tmp_path: Path) -> None:
    (tmp_path / "gt.txt").write_text("1,1,10,20\n", encoding="utf-8")
    with pytest.raises(ConversionError, match=r"gt\.txt: line 1 has 4 fields"):
        write_cvat_export(tmp_path / "gt.txt", tmp_path / "export.zip")
    assert not (tmp_path / "export.zip").exists()
