"""Tests for tracker.boxes: the four box conversions, hand-computed cases and round trips."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from tracker import cxcywh_to_xyxy, xywh_to_xyxy, xyxy_to_cxcywh, xyxy_to_xywh
from tracker.boxes import FloatArray

Convert = Callable[[FloatArray], FloatArray]

CASES = [
    pytest.param(xywh_to_xyxy, [[10.0, 20.0, 30.0, 40.0]], [[10.0, 20.0, 40.0, 60.0]], id="xywh_to_xyxy"),
    pytest.param(xyxy_to_xywh, [[10.0, 20.0, 40.0, 60.0]], [[10.0, 20.0, 30.0, 40.0]], id="xyxy_to_xywh"),
    pytest.param(xyxy_to_cxcywh, [[10.0, 20.0, 40.0, 60.0]], [[25.0, 40.0, 30.0, 40.0]], id="xyxy_to_cxcywh"),
    pytest.param(cxcywh_to_xyxy, [[25.0, 40.0, 30.0, 40.0]], [[10.0, 20.0, 40.0, 60.0]], id="cxcywh_to_xyxy"),
    pytest.param(
        xyxy_to_cxcywh, [[0.0, 0.0, 1.0, 3.0]], [[0.5, 1.5, 1.0, 3.0]], id="xyxy_to_cxcywh-odd-size"
    ),
    pytest.param(
        cxcywh_to_xyxy, [[-5.0, 2.0, 4.0, 0.0]], [[-7.0, 2.0, -3.0, 2.0]], id="cxcywh_to_xyxy-negative-flat"
    ),
    pytest.param(xywh_to_xyxy, [1.0, 2.0, 3.0, 4.0], [[1.0, 2.0, 4.0, 6.0]], id="xywh_to_xyxy-single-box"),
    pytest.param(xyxy_to_xywh, [1.0, 2.0, 4.0, 6.0], [[1.0, 2.0, 3.0, 4.0]], id="xyxy_to_xywh-single-box"),
]


@pytest.mark.parametrize(("convert", "boxes", "expected"), CASES)
def test_conversion_hand_computed(convert: Convert, boxes: list[float], expected: list[list[float]]) -> None:
    out = convert(np.asarray(boxes))
    assert out.dtype == np.float64
    assert out.shape == (len(expected), 4)
    np.testing.assert_array_equal(out, np.asarray(expected))


ALL = [xywh_to_xyxy, xyxy_to_xywh, xyxy_to_cxcywh, cxcywh_to_xyxy]


@pytest.mark.parametrize("convert", [pytest.param(f, id=f.__name__) for f in ALL])
@pytest.mark.parametrize(
    "boxes", [pytest.param(np.zeros((0, 4)), id="empty-2d"), pytest.param(np.zeros(0), id="empty-1d")]
)
def test_conversion_of_no_boxes(convert: Convert, boxes: FloatArray) -> None:
    assert convert(boxes).shape == (0, 4)


@pytest.mark.parametrize("convert", [pytest.param(f, id=f.__name__) for f in ALL])
def test_conversion_returns_a_new_array(convert: Convert) -> None:
    boxes = np.array([[1.0, 2.0, 5.0, 8.0]])
    before = boxes.copy()
    out = convert(boxes)
    out[0, 0] = 99.0
    np.testing.assert_array_equal(boxes, before)


ROUND_TRIPS = [
    pytest.param(xywh_to_xyxy, xyxy_to_xywh, id="xywh-xyxy-xywh"),
    pytest.param(xyxy_to_xywh, xywh_to_xyxy, id="xyxy-xywh-xyxy"),
    pytest.param(xyxy_to_cxcywh, cxcywh_to_xyxy, id="xyxy-cxcywh-xyxy"),
    pytest.param(cxcywh_to_xyxy, xyxy_to_cxcywh, id="cxcywh-xyxy-cxcywh"),
]


@pytest.mark.parametrize(("forward", "back"), ROUND_TRIPS)
def test_round_trip(forward: Convert, back: Convert) -> None:
    rng = np.random.default_rng(7)
    # the first two columns a position, the last two a size
    boxes = np.concatenate([rng.uniform(-500, 2000, (50, 2)), rng.uniform(0.5, 400, (50, 2))], axis=1)
    if forward in (xyxy_to_xywh, xyxy_to_cxcywh):
        boxes = xywh_to_xyxy(boxes)
    np.testing.assert_allclose(back(forward(boxes)), boxes, rtol=0, atol=1e-9)


def test_round_trip_exact_on_dyadic_values() -> None:
    # halves and integers are exact in float64, so the round trip is too
    xywh = np.array([[0.5, 1.5, 2.25, 3.0], [100.0, 200.0, 31.0, 17.0]])
    np.testing.assert_array_equal(xyxy_to_xywh(cxcywh_to_xyxy(xyxy_to_cxcywh(xywh_to_xyxy(xywh)))), xywh)
