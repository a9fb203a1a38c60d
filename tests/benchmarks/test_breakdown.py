"""benchmarks/breakdown.py: the count explained, with what the detector left to count."""

from __future__ import annotations

import numpy as np
import pytest
from benchmark_modules import load_benchmark


@pytest.fixture(scope="module")
def bd():
    return load_benchmark("breakdown")


def rows(*boxes: tuple[int, int, float, float]) -> np.ndarray:
    """(frame, id, x, y) with 100x100 boxes, as [frame, id, x, y, w, h] rows."""
    return np.array([[f, i, x, y, 100.0, 100.0] for f, i, x, y in boxes], dtype=np.float64).reshape(-1, 6)


# three bunches in frames 1-3: bunch 1 at x=0, bunch 2 at x=300, bunch 3 at x=600
GT = rows(*[(f, i, 300.0 * (i - 1), 0.0) for f in (1, 2, 3) for i in (1, 2, 3)])

# bunch 1 twice in frame 1 (one frame), bunches 2 and 3 in two frames each
DOUBLE = ((1, -1, 0, 0), (1, -1, 5, 5), (1, -1, 300, 0), (2, -1, 300, 0), (1, -1, 600, 0), (3, -1, 600, 0))

CASES = {
    "bunch 1 detected every frame, 2 once, 3 never": (
        rows((1, -1, 0, 0), (2, -1, 2, 0), (3, -1, 0, 3), (2, -1, 300, 0)),
        (1, 1),
    ),
    "a detection beside a bunch (IoU < 0.5) does not count": (
        rows((1, -1, 60, 0), (1, -1, 300, 0), (2, -1, 300, 0), (1, -1, 600, 0)),
        (1, 1),
    ),
    "two detections on one bunch in one frame count once": (rows(*DOUBLE), (0, 1)),
    "no detections at all": (rows(), (3, 0)),
}


@pytest.mark.parametrize("name", CASES)
def test_never_detected_and_detected_once(bd, name: str) -> None:
    detections, (never, once) = CASES[name]
    tracks = rows(*[(f, 7, 0.0, 0.0) for f in (1, 2, 3)])  # one track on bunch 1
    b = bd.breakdown("seq", GT, tracks, detections)
    assert (b.never_detected, b.detected_once) == (never, once)
    assert (b.track_ids, b.missed, b.count_error) == (1, 2, -2)
    assert b.track_ids - b.gt_bunches == b.splits + b.false_tracks - b.missed


def test_without_detections_the_columns_are_left_out(bd, capsys: pytest.CaptureFixture[str]) -> None:
    b = bd.breakdown("seq", GT, rows(*[(f, 7, 0.0, 0.0) for f in (1, 2, 3)]))
    assert b.never_detected is None
    bd.print_table([b])
    assert "never detected" not in capsys.readouterr().out
    b2 = bd.breakdown("seq", GT, rows((1, 7, 0.0, 0.0)), rows((1, -1, 0, 0)))
    bd.print_table([b2])
    out = capsys.readouterr().out
    assert "| never detected | detected once |" in out and "| 2 | 1 |" in out


@pytest.mark.parametrize(
    ("photos", "kind"),
    [
        (["CFR_1621", "CFR_1638"], "CFR"),
        (["CSV_1877"], "CSV"),
        (["CSV_1877", "CFR_1621"], "mixed"),
        ([], "mixed"),
    ],
)
def test_variety(bd, photos: list[str], kind: str) -> None:
    assert bd.variety(photos) == kind


def test_by_variety_sums_each_variety_apart(bd, capsys: pytest.CaptureFixture[str]) -> None:
    one = bd.breakdown("A", GT, rows((1, 7, 0, 0)), rows((1, -1, 0, 0)))  # -2
    four = rows((1, 7, 0, 0), (1, 8, 300, 0), (1, 9, 600, 0), (1, 10, 900, 0))  # one false track
    two = bd.breakdown("B", GT, four, rows())  # +1
    bd.print_by_variety({"run": [one, two]}, {"A": "CFR", "B": "CSV"})
    out = capsys.readouterr().out.splitlines()
    assert any(line.startswith("| run | CFR | 1 | 3 | 2 (66.7%) |") for line in out)
    assert any(line.startswith("| run | CSV | 1 | 3 | 1 (33.3%) | 0 | 1 | 0 | 3 | 0 |") for line in out)
