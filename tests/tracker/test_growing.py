"""Arrays that grow by doubling (the row frame's transforms, the keyframes' index)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.growing import with_room


@pytest.mark.parametrize(
    ("name", "shape", "used", "length"),
    [
        ("empty: a first allocation", (0, 3, 3), 0, 64),
        ("room left: the same array", (64, 2), 10, 64),
        ("full: twice as long", (64, 2), 64, 128),
        ("full, one column", (200,), 200, 400),
    ],
)
def test_room_for_the_next_row(name: str, shape: tuple[int, ...], used: int, length: int) -> None:
    rows = np.arange(int(np.prod(shape)), dtype=np.float64).reshape(shape)
    out = with_room(rows, used)
    assert out.shape == (length, *shape[1:]) and out.dtype == np.float64, name
    assert (out is rows) == (length == len(rows)), name
    np.testing.assert_array_equal(out[:used], rows[:used])
    assert not out[len(rows) :].any()
