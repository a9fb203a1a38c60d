"""Tests for tracker.cmc_retry: a second estimator where the first fails (a jerk past LK's reach)."""

from __future__ import annotations

import numpy as np
import pytest
from cmc_frames import H, W, grid_error, textured_image, tolerance, translation, warp

from tracker import (
    AgriSORT,
    ConfigError,
    IdentityEstimator,
    LKEstimator,
    ORBEstimator,
    RetryEstimator,
    TrackerConfig,
    make_estimator,
)
from tracker.cmc_base import FIRST_FRAME, OVEREXPOSED

JERK = translation(220.0, 30.0)  # 110 px at the 640 px working width: past a 2-level, 15 px LK window


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    return textured_image(seed=77)


def retry() -> RetryEstimator:
    est = make_estimator("lk-affine", retry="orb-affine")
    assert isinstance(est, RetryEstimator)
    return est


def test_the_jerk_is_past_lk_alone(texture: np.ndarray) -> None:
    lk = make_estimator("lk-affine")
    lk.estimate(texture)
    assert not lk.estimate(warp(texture, JERK)).ok


def test_a_jerk_lk_cannot_follow_is_recovered_by_orb(texture: np.ndarray) -> None:
    est = retry()
    est.estimate(texture)
    motion = est.estimate(warp(texture, JERK))
    assert motion.ok
    assert grid_error(motion.matrix, JERK, W, H) < tolerance("orb", W)
    assert (est.retries, est.recovered) == (1, 1)
    # the next, ordinary step is LK's again (no retry), from the jerked frame
    step = translation(6.0, -2.0)
    again = est.estimate(warp(texture, step @ JERK))
    assert again.ok and grid_error(again.matrix, step, W, H) < tolerance("lk", W)
    assert est.retries == 1


def test_where_lk_succeeds_the_estimate_is_lks_own(texture: np.ndarray) -> None:
    est, lk = retry(), make_estimator("lk-affine")
    frames = [texture] + [warp(texture, translation(4.0 * k, 1.0 * k)) for k in range(1, 4)]
    for frame in frames:
        a, b = est.estimate(frame), lk.estimate(frame)
        assert (a.ok, a.reason) == (b.ok, b.reason)
        np.testing.assert_array_equal(a.matrix, b.matrix)
    assert est.retries == 0


@pytest.mark.parametrize(
    ("name", "second", "reason"),
    [
        ("the first frame: nothing to match", None, FIRST_FRAME),
        ("an over-exposed frame", "bright", OVEREXPOSED),
    ],
)
def test_not_retried(name: str, second: str | None, reason: str, texture: np.ndarray) -> None:
    est = retry()
    first = est.estimate(texture)
    motion = first if second is None else est.estimate(np.full_like(texture, 250))
    assert not motion.ok and motion.reason == reason, name
    assert est.retries == 0


def test_both_failing_gives_the_first_ones_failure(texture: np.ndarray) -> None:
    est = retry()
    est.estimate(texture)
    motion = est.estimate(np.full_like(texture, 90))  # a uniform frame: no corners, no features
    assert not motion.ok
    np.testing.assert_array_equal(motion.matrix, np.eye(3))
    assert (est.retries, est.recovered) == (1, 0)


def test_reset_forgets_the_previous_frame(texture: np.ndarray) -> None:
    est = retry()
    est.estimate(texture)
    est.reset()
    motion = est.estimate(warp(texture, JERK))
    assert motion.reason == FIRST_FRAME and est.retries == 0


def test_working_widths_must_agree() -> None:
    with pytest.raises(ConfigError, match="same width"):
        RetryEstimator(LKEstimator(work_width=640), ORBEstimator(work_width=320))


def test_no_retry_for_a_static_camera_or_by_the_same_method() -> None:
    assert isinstance(make_estimator("none", retry="orb-affine"), IdentityEstimator)
    assert isinstance(make_estimator("orb-affine", retry="orb-affine"), ORBEstimator)
    assert isinstance(make_estimator("lk-affine", retry="none"), LKEstimator)


def test_presets_and_a_wrong_method() -> None:
    assert TrackerConfig.preset("default").cmc_retry == "orb-affine"
    assert TrackerConfig.preset("paper").cmc_retry == "none"
    with pytest.raises(ConfigError, match="retry method 'sift'"):
        TrackerConfig.preset("default", cmc_retry="sift")


@pytest.mark.parametrize(("cmc_retry", "failures"), [("orb-affine", 0), ("none", 1)])
def test_the_tracker_keeps_its_track_through_the_jerk(
    cmc_retry: str, failures: int, texture: np.ndarray
) -> None:
    """A static bunch, detected in every frame, across a jerk: carried there only with the retry."""
    tracker = AgriSORT(TrackerConfig.preset("default", cmc_retry=cmc_retry))
    box = np.array([[500.0, 300.0, 580.0, 400.0]])
    total = np.eye(3)
    steps = [np.eye(3), translation(5.0, 0.0), translation(5.0, 0.0), JERK, translation(5.0, 0.0)]
    ids, sources = [], []
    for step in steps:
        total = step @ total
        frame = warp(texture, total)
        moved = np.array([[*(total @ [500.0, 300.0, 1.0])[:2], *(total @ [580.0, 400.0, 1.0])[:2]]])
        out = tracker.update(moved if len(ids) else box, np.array([0.9]), frame)
        ids.append(set(out.ids.tolist()))
        sources.append(out.motion_source)
    assert tracker.motion_failures == failures
    assert sources[3] == ("estimate" if failures == 0 else "fallback-last")
    if failures == 0:
        assert ids[-1] == ids[1] and len(ids[-1]) == 1  # one bunch, one id, before and after the jerk
