"""Re-registration against the remembered bunches: the drift that several remembered tracks agree on is
undone before they are re-found (a loop closure); one coincidence is not enough."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tracker import AgriSORT, TrackerConfig
from tracker.reregister import map_offset

ROW = np.array([[150, 200], [330, 260], [520, 190], [700, 280], [880, 220]], float)  # bunch centres
SIZE = np.array([80.0, 110.0])
SHIFT = np.array([40.0, -25.0])  # a drift of half a box
OTHER = np.array([-60.0, 30.0])
FAR = np.array([0.0, 400.0])  # more than 1.5 box heights


def _boxes(centres: np.ndarray) -> np.ndarray:
    return np.column_stack([centres, np.tile(SIZE, (len(centres), 1))])


CASES = [
    pytest.param(ROW, ROW + SHIFT, 3, SHIFT, id="the-row-seen-again-shifted"),
    pytest.param(ROW[:2], ROW[:2] + SHIFT, 2, SHIFT, id="two-agree-is-enough-at-support-2"),
    pytest.param(ROW[:2], ROW[:2] + SHIFT, 3, None, id="two-are-not-at-support-3"),
    pytest.param(ROW, ROW[[0]] + SHIFT, 2, None, id="one-detection-is-a-coincidence"),
    pytest.param(ROW, ROW + FAR, 2, None, id="beyond-the-largest-shift"),
    pytest.param(
        ROW,
        np.vstack([ROW[:3] + SHIFT, ROW[3:] + OTHER]),
        2,
        SHIFT,
        id="the-larger-consensus-wins",
    ),
]


@pytest.mark.parametrize(("tracks", "dets", "support", "expected"), CASES)
def test_map_offset(tracks: np.ndarray, dets: np.ndarray, support: int, expected: np.ndarray | None) -> None:
    got = map_offset(_boxes(tracks), _boxes(dets), min_support=support)
    if expected is None:
        assert got is None
    else:
        assert got is not None
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_sizes_must_be_alike() -> None:
    dets = np.column_stack([ROW + SHIFT, np.tile(SIZE * 3, (len(ROW), 1))])
    assert map_offset(_boxes(ROW), dets) is None


def _walk_back(config: TrackerConfig, drift: float) -> tuple[int, int]:
    """Five bunches seen, left for 3 s, seen again with the camera motion's chained drift of ``drift`` px:
    returns (ids given out, re-registrations)."""
    tracker = AgriSORT(replace(config, max_coast_s=0.5))
    eye = np.eye(3)
    away = np.array([[1.0, 0.0, -2000.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    back = np.linalg.inv(away) @ np.array([[1.0, 0.0, drift], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    scores = np.full(len(ROW), 0.9)
    boxes = np.hstack([ROW - SIZE / 2, ROW + SIZE / 2])
    for k in range(120):
        if k < 30:
            tracker.update(boxes, scores, motion=eye, image_size=(1100, 500))
        elif k == 30:
            tracker.update(np.zeros((0, 4)), np.zeros(0), motion=away, image_size=(1100, 500))
        elif k < 90:
            tracker.update(np.zeros((0, 4)), np.zeros(0), motion=eye, image_size=(1100, 500))
        elif k == 90:  # back where it was; the estimate of the way back was off by ``drift``
            tracker.update(boxes, scores, motion=back, image_size=(1100, 500))
        else:
            tracker.update(boxes, scores, motion=eye, image_size=(1100, 500))
    return tracker.track_count, tracker.reregistrations


def test_re_registration_alone_refinds_a_drifted_row() -> None:
    """Without loop closures, the offset the remembered bunches agree on is applied as it is."""
    alone = TrackerConfig.preset("default", fps=30.0, loop_closure=False)
    assert alone.reregister and alone.reregister_support == 2
    ids, closures = _walk_back(alone, drift=60.0)  # 0.75 box widths: IoU below memory_iou
    assert (ids, closures) == (5, 1)
    without = replace(alone, reregister=False)
    assert _walk_back(without, drift=60.0)[0] > 5  # the same walk without: new ids for bunches seen again


def test_the_default_preset_never_applies_an_offset_the_image_does_not_confirm() -> None:
    """The default closes loops with the image: here there is none, so the bunches' offset stays a
    proposal (applied, it could be one bunch spacing on a row of look-alike bunches)."""
    default = TrackerConfig.preset("default", fps=30.0)
    assert default.loop_closure and default.reregister
    assert _walk_back(default, drift=60.0) == (10, 0)


def test_no_drift_no_shift() -> None:
    ids, _ = _walk_back(TrackerConfig.preset("default", fps=30.0), drift=0.0)
    assert ids == 5


def test_the_paper_preset_does_not_reregister() -> None:
    assert not TrackerConfig.preset("paper").reregister
