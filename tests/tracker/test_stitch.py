"""Offline stitching in the row frame: named cases built with a known camera motion."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from tracker import InputError, RowFrame, stitch

stitch_module = importlib.import_module("tracker.stitch")  # the module (tracker.stitch is the function)


def _pan(frames: int, dx: float, size: tuple[int, int] | None = None) -> RowFrame:
    """A camera panning so that the scene moves ``dx`` px per frame in the image (``size``: the image's)."""
    row = RowFrame()
    for _ in range(frames):
        row.add(np.array([[1.0, 0.0, dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), size)
    return row


def _seen(
    tid: int, frames: range, x: float, dx: float, size: float = 60.0
) -> list[tuple[int, int, list[float]]]:
    """A static bunch at row-frame x, seen in ``frames`` under the pan (its image x moves by dx a frame)."""
    return [(k, tid, [x + dx * k, 100.0, x + dx * k + size, 100.0 + size]) for k in frames]


def _cut(boxes: list[tuple[int, int, list[float]]], width: float) -> list[tuple[int, int, list[float]]]:
    """The boxes as an image ``width`` px wide shows them: cut at its left and right borders."""
    return [(k, t, [max(b[0], 0.0), b[1], min(b[2], width), b[3]]) for k, t, b in boxes]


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


# A 640 px wide image: bunch 1 (row x 200-260) is whole in frames 0-19 and leaves at the left border in
# frames 41-51.
WIDTH = 640
BORDER_CASES = [
    pytest.param(
        # remembered across frames 0-79 with a gap, while a second tracklet had it in frames 30-39
        _seen(1, [*range(0, 10), *range(70, 80)], 300, DX) + _seen(2, range(30, 40), 303, DX),
        {1: 1, 2: 1},
        id="within-a-remembered-tracklets-gap",
    ),
    pytest.param(
        # a neighbour just below, seen in that gap: near (0.8 box sizes) but their boxes barely overlap
        _seen(1, [*range(0, 10), *range(70, 80)], 300, DX)
        + [(k, 2, [b[0], b[1] + 50, b[2], b[3] + 50]) for k, _, b in _seen(2, range(30, 40), 300, DX)],
        {1: 1, 2: 2},
        id="a-neighbour-in-a-remembered-tracklets-gap",
    ),
    pytest.param(
        # the camera comes back (image x grows again): seen only cut at the left border, a 25 px part
        _seen(1, range(0, 20), 200, DX) + [(k, 2, [0.0, 100.0, 25.0, 160.0]) for k in range(60, 66)],
        {1: 1, 2: 2},  # its centre is a box from the whole one's: too far unless it is a part
        id="part-far-from-a-neighbour",
    ),
    pytest.param(
        _seen(1, range(0, 20), 200, DX) + _cut(_seen(2, range(48, 52), 200, DX), WIDTH),  # 20 to 5 px wide
        {1: 1, 2: 1},
        id="a-part-at-the-border-joins-its-bunch",
    ),
    pytest.param(
        # two parts seen at the border (their sizes say nothing): one bunch where they coincide ...
        _cut(_seen(1, range(40, 44), 200, DX), WIDTH)
        + _cut(_seen(2, range(45, 48), 200, DX, size=200.0), WIDTH),
        {1: 1, 2: 1},
        id="two-parts-of-one-bunch",
    ),
    pytest.param(
        # ... and apart where they do not
        _cut(_seen(1, range(40, 44), 200, DX), WIDTH)
        + [
            (k, 2, [b[0], b[1] + 300, b[2], b[3] + 300])
            for k, _, b in _cut(_seen(2, range(45, 48), 200, DX), WIDTH)
        ],
        {1: 1, 2: 2},
        id="two-parts-of-two-bunches",
    ),
]


@pytest.mark.parametrize(("boxes", "expected"), BORDER_CASES)
def test_stitch_at_the_border(boxes: list[tuple[int, int, list[float]]], expected: dict[int, int]) -> None:
    assert _run(boxes, _pan(80, DX, (WIDTH, 480))) == expected


def test_border_edges() -> None:
    row = _pan(2, 0.0, (WIDTH, 480))
    boxes = np.array([[0, 10, 50, 60], [10, 10, 50, 60], [600, 400, 640, 480]], dtype=float)
    assert row.at_border(1, boxes).tolist() == [True, False, True]
    # without the image size only the left and top borders are known
    assert _pan(2, 0.0).at_border(1, boxes).tolist() == [True, False, False]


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


@pytest.mark.parametrize("block", [None, 3], ids=["default-blocks", "blocks-of-3"])
def test_a_long_row_joins_each_bunchs_own_passes_only(
    block: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Hundreds of bunches, three passes each, seen up to 0.4 box apart (drift), 2.5 boxes between bunches.

    Each bunch's three tracklets are one id and no two bunches share one, whatever the order of the ids
    along the row and however the tracklets fall into the blocks that are tested together (blocks of 3:
    almost every pair straddles two); one much wider bunch (a close-up) is seen 4 of its small
    neighbours' sizes apart, which only the reach of the widest box finds.
    """
    if block is not None:
        monkeypatch.setattr(stitch_module, "_BLOCK", block)
    rng = np.random.default_rng(7)
    bunches, passes, spacing = 260, 3, 150.0
    wide = 130  # this bunch is 400 px wide, its passes 240 px apart; its neighbours 60 px
    boxes: list[tuple[int, int, list[float]]] = []
    for b in rng.permutation(bunches).tolist():  # ids given in no order along the row
        for p in range(passes):
            start = 40 * p + int(rng.integers(0, 20))
            if b == wide:
                x, size = b * spacing - 170 + 120.0 * p, 400.0
            else:
                x, size = b * spacing + float(rng.uniform(-12.0, 12.0)), 60.0
            boxes += _seen(1 + b * passes + p, range(start, start + 8), x, 0.0, size)
    frames = np.array([k for k, _, _ in boxes])
    ids = np.array([t for _, t, _ in boxes])
    xyxy = np.array([q for _, _, q in boxes])
    result = stitch(frames, ids, xyxy, _pan(140, 0.0))
    assert result.tracks_before == bunches * passes
    for b in range(bunches):
        own = {result.final_id[1 + b * passes + p] for p in range(passes)}
        assert len(own) == 1, f"bunch {b}: {own}"
    assert result.tracks_after == bunches


def test_no_boxes_no_tracklets() -> None:
    result = stitch(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), _pan(3, DX))
    assert (result.final_id, result.merges, result.tracks_before, result.tracks_after) == ({}, [], 0, 0)


def test_a_walk_of_boxes_is_placed_a_chunk_at_a_time_as_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    module = importlib.import_module("tracker.rowframe")
    rng = np.random.default_rng(8)
    row = RowFrame()
    for _ in range(300):
        m = np.eye(3)
        m[:2, :2] += rng.normal(0, 0.01, (2, 2))
        m[:2, 2] = rng.normal(-4, 2, 2)
        row.add(m, (1280, 720))
    frames = rng.integers(0, 300, 5000)
    xy = rng.uniform(0, 1200, (5000, 2))
    boxes = np.column_stack([xy, xy + rng.uniform(20, 80, (5000, 2))])
    whole = row.to_row(frames, boxes)
    monkeypatch.setattr(module, "_TO_ROW_CHUNK", 777)
    assert np.array_equal(row.to_row(frames, boxes), whole)


@pytest.mark.parametrize("boxes", [pytest.param(c.values[0], id=c.id) for c in CASES + BORDER_CASES])
def test_float32_boxes_stitch_as_their_float64_values(
    boxes: list[tuple[int, int, list[float]]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """process holds its boxes as float32 and the row frame widens them a chunk at a time: the same ids,
    positions and border tests as the float64 values of those boxes."""
    import importlib

    row = _pan(80, DX, (WIDTH, 480))
    frames = np.array([b[0] for b in boxes])
    ids = np.array([b[1] for b in boxes])
    small = np.array([b[2] for b in boxes], np.float32) + np.float32(0.3)  # not whole pixels
    wide = small.astype(np.float64)
    monkeypatch.setattr(importlib.import_module("tracker.rowframe"), "_TO_ROW_CHUNK", 5)
    assert np.array_equal(row.to_row(frames, small), row.to_row(frames, wide))
    assert np.array_equal(row.at_border(frames, small), row.at_border(frames, wide))
    assert stitch(frames, ids, small, row).final_id == stitch(frames, ids, wide, row).final_id
