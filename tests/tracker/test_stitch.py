"""Offline stitching in the row frame: named cases built with a known camera motion."""

from __future__ import annotations

import numpy as np
import pytest

from tracker import InputError, RowFrame, stitch


def _pan(frames: int, dx: float) -> RowFrame:
    """A camera panning so that the scene moves ``dx`` px per frame in the image."""
    row = RowFrame()
    for _ in range(frames):
        row.add(np.array([[1.0, 0.0, dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    return row


def _seen(
    tid: int, frames: range, x: float, dx: float, size: float = 60.0
) -> list[tuple[int, int, list[float]]]:
    """A static bunch at row-frame x, seen in ``frames`` under the pan (its image x moves by dx a frame)."""
    return [(k, tid, [x + dx * k, 100.0, x + dx * k + size, 100.0 + size]) for k in frames]


def _run(boxes: list[tuple[int, int, list[float]]], row: RowFrame) -> dict[int, int]:
    frames = np.array([b[0] for b in boxes])
    ids = np.array([b[1] for b in boxes])
    xyxy = np.array([b[2] for b in boxes])
    return stitch(frames, ids, xyxy, row).final_id


DX = -5.0
CASES = [
    pytest.param(
        _seen(1, range(0, 20), 300, DX) + _seen(2, range(60, 80), 300, DX),
        {1: 1, 2: 1},
        id="one-bunch-seen-twice",
    ),
    pytest.param(
        _seen(1, range(0, 20), 300, DX) + _seen(2, range(60, 80), 700, DX), {1: 1, 2: 2}, id="two-bunches"
    ),
    pytest.param(
        _seen(1, range(0, 20), 300, DX) + _seen(2, range(10, 30), 310, DX),
        {1: 1, 2: 2},
        id="seen-together-never-merge",
    ),
    pytest.param(
        _seen(1, range(0, 20), 300, DX) + _seen(2, range(60, 80), 300, DX, size=150.0),
        {1: 1, 2: 2},
        id="size-differs",
    ),
    pytest.param(
        _seen(1, range(0, 10), 300, DX) + _seen(2, range(30, 40), 305, DX) + _seen(3, range(70, 80), 298, DX),
        {1: 1, 2: 1, 3: 1},
        id="three-fragments-one-id",
    ),
    pytest.param(
        _seen(1, range(0, 20), 300, DX)
        + _seen(2, range(0, 20), 420, DX)
        + _seen(3, range(60, 80), 302, DX)
        + _seen(4, range(60, 80), 418, DX),
        {1: 1, 2: 2, 3: 1, 4: 2},
        id="two-neighbours-each-to-its-own",
    ),
]


@pytest.mark.parametrize(("boxes", "expected"), CASES)
def test_stitch(boxes: list[tuple[int, int, list[float]]], expected: dict[int, int]) -> None:
    assert _run(boxes, _pan(80, DX)) == expected


def test_merges_are_recorded() -> None:
    boxes = (
        _seen(1, range(0, 10), 300, DX) + _seen(2, range(30, 40), 305, DX) + _seen(3, range(70, 80), 298, DX)
    )
    frames = np.array([b[0] for b in boxes])
    result = stitch(frames, np.array([b[1] for b in boxes]), np.array([b[2] for b in boxes]), _pan(80, DX))
    assert (result.tracks_before, result.tracks_after) == (3, 1)
    assert [(m.kept, m.merged, m.gap_frames) for m in result.merges] == [(1, 2, 21), (1, 3, 31)]
    assert all(0 <= m.distance < 1.0 for m in result.merges)


def test_row_frame_undoes_the_camera_motion() -> None:
    row = _pan(50, DX)
    for k in (0, 10, 49):
        pos = row.to_row(k, np.array([[300 + DX * k, 100, 360 + DX * k, 160]]))
        np.testing.assert_allclose(pos, [[330.0, 130.0, 60.0, 60.0]], atol=1e-9)
    zoom = RowFrame()
    zoom.add(np.eye(3))
    zoom.add(np.diag([2.0, 2.0, 1.0]))
    np.testing.assert_allclose(zoom.to_row(1, np.array([[200, 200, 320, 320]])), [[130.0, 130.0, 60.0, 60.0]])


def test_bad_input() -> None:
    with pytest.raises(InputError, match="one entry per box"):
        stitch(np.array([0, 1]), np.array([1]), np.zeros((2, 4)), _pan(2, 0.0))
    with pytest.raises(InputError, match="outside the row frame"):
        stitch(np.array([5]), np.array([1]), np.zeros((1, 4)), _pan(2, 0.0))
    with pytest.raises(InputError, match="finite 3x3"):
        RowFrame().add(np.full((3, 3), np.nan))
