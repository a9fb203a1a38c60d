"""Tests for tracker.cmc: camera-motion estimation on synthetic warps and on real frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from cmc_frames import (
    H,
    W,
    about_centre,
    grid_error,
    mild_homography,
    textured_image,
    tolerance,
    translation,
    warp,
)

import tracker
from tracker import CMC_METHODS, CameraMotion, IdentityEstimator, LKEstimator, ORBEstimator, make_estimator

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
MOT17_MINI = SHARED / "reference" / "mot17_mini"
REAL_SEQUENCES = ["MOT17-05-FRCNN", "MOT17-10-FRCNN"]

ESTIMATING = [m for m in CMC_METHODS if m != "none"]


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    return textured_image(seed=2024)


# ----------------------------------------------------------------------------- synthetic warps

AFFINE_WARPS = {
    "translate-3px": translation(3.0, -2.0),
    "translate-12px": translation(-12.0, 7.5),
    "translate-30px": translation(30.0, -20.0),
    "rotate-1.5deg": about_centre(angle_deg=1.5),
    "rotate-minus-1deg-shift": translation(6.0, 3.0) @ about_centre(angle_deg=-1.0),
    "zoom-1.02": about_centre(scale=1.02),
}
HOMOGRAPHY_WARPS = {**AFFINE_WARPS, "mild-homography": mild_homography()}

SYNTHETIC_CASES = [
    pytest.param(method, name, warps[name], id=f"{method}-{name}")
    for method in ESTIMATING
    for warps in [HOMOGRAPHY_WARPS if method.endswith("homography") else AFFINE_WARPS]
    for name in warps
]


@pytest.mark.parametrize(("method", "name", "truth"), SYNTHETIC_CASES)
def test_estimator_recovers_known_warp(
    method: str, name: str, truth: np.ndarray, texture: np.ndarray
) -> None:
    est = make_estimator(method)
    first = est.estimate(texture)
    assert not first.ok
    assert first.reason == "first frame"
    motion = est.estimate(warp(texture, truth))
    assert motion.ok, motion.reason
    assert motion.reason == "ok"
    assert motion.inliers >= est.min_inliers
    assert motion.matrix.shape == (3, 3)
    assert np.all(np.isfinite(motion.matrix))
    if method.endswith("affine"):
        np.testing.assert_allclose(motion.matrix[2], [0.0, 0.0, 1.0], atol=1e-12)
    err = grid_error(motion.matrix, truth, W, H)
    tol = tolerance(method, W)
    assert err < tol, f"{method} on {name}: mean grid error {err:.3f} px"
    # and it is a far better estimate than the identity would be (for a non-trivial warp)
    assert err < 0.5 * grid_error(np.eye(3), truth, W, H)


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_estimate_chains_over_three_frames(method: str, texture: np.ndarray) -> None:
    step1, step2 = translation(8.0, -4.0), translation(-5.0, 9.0)
    f1 = warp(texture, step1)
    f2 = warp(texture, step2 @ step1)
    est = make_estimator(method)
    est.estimate(texture)
    m1 = est.estimate(f1)
    m2 = est.estimate(f2)
    assert m1.ok and m2.ok
    tol = tolerance(method, W)
    # the second estimate is frame1 -> frame2, not frame0 -> frame2
    assert grid_error(m2.matrix, step2, W, H) < tol


# frame-to-frame camera paths (x shifts in px, y a third of x): the LK estimators start from the
# last motion, so stops, reversals (a U-turn along the row) and speed changes must still be right
CAMERA_PATHS = {
    "steady-pan-30": [30.0, 30.0, 30.0, 30.0],
    "fast-pan-60": [60.0, 60.0, 60.0],
    "pan-then-stop": [30.0, 30.0, 0.0, 0.0],
    "u-turn": [30.0, 30.0, -30.0, -30.0],
    "fast-u-turn": [60.0, 60.0, -60.0, -60.0],
    "accelerate": [5.0, 10.0, 20.0, 40.0],
    "jitter": [3.0, -2.0, 4.0, -3.0],
}


@pytest.mark.parametrize("path", list(CAMERA_PATHS), ids=list(CAMERA_PATHS))
@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
@pytest.mark.slow
def test_camera_path_every_step_recovered(method: str, path: str, texture: np.ndarray) -> None:
    est = make_estimator(method)
    est.estimate(texture)
    total = np.eye(3)
    tol = tolerance(method, W)
    for k, tx in enumerate(CAMERA_PATHS[path]):
        step = translation(tx, tx / 3)
        total = step @ total
        motion = est.estimate(warp(texture, total))
        assert motion.ok, f"step {k}: {motion.reason}"
        err = grid_error(motion.matrix, step, W, H)
        assert err < tol, f"step {k} ({tx} px): mean grid error {err:.3f} px"


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_beyond_range_pan_fails_rather_than_lies(method: str, texture: np.ndarray) -> None:
    # 120 px per frame at 1280 wide is past the LK pyramid's reach: either right or a failure
    est = make_estimator(method)
    est.estimate(texture)
    total = np.eye(3)
    for _ in range(3):
        step = translation(120.0, 0.0)
        total = step @ total
        motion = est.estimate(warp(texture, total))
        if motion.ok:
            assert grid_error(motion.matrix, step, W, H) < tolerance(method, W)
        else:
            np.testing.assert_array_equal(motion.matrix, np.eye(3))


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_reset_makes_next_frame_a_first_frame(method: str, texture: np.ndarray) -> None:
    est = make_estimator(method)
    est.estimate(texture)
    assert est.estimate(warp(texture, translation(5.0, 0.0))).ok
    est.reset()
    again = est.estimate(texture)
    assert not again.ok
    assert again.reason == "first frame"


@pytest.mark.parametrize("work_width", [0, 320], ids=["full-resolution", "work-320"])
def test_working_resolution_is_converted_back_to_full_pixels(work_width: int, texture: np.ndarray) -> None:
    truth = translation(14.0, -6.0)
    est = make_estimator("lk-affine", work_width=work_width)
    est.estimate(texture)
    motion = est.estimate(warp(texture, truth))
    assert motion.ok
    scale = 1.0 if work_width == 0 else W / work_width
    assert grid_error(motion.matrix, truth, W, H) < 0.5 * scale
    np.testing.assert_allclose(motion.matrix[:2, 2], truth[:2, 2], atol=0.5 * scale)


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_prepared_reuses_the_estimated_frames_grey_image_only(method: str, texture: np.ndarray) -> None:
    est = make_estimator(method, retry="orb-affine") if method.startswith("lk") else make_estimator(method)
    frame = texture.copy()
    est.estimate(frame)
    first = est.prepared(frame)
    assert est.prepared(frame) is first  # the image estimate() made, not a new one
    np.testing.assert_array_equal(first, est.prepare(frame))
    frame[:] = 255 - frame  # the same array with new pixels: a caller re-using its buffer
    est.estimate(frame)
    np.testing.assert_array_equal(est.prepared(frame), est.prepare(frame))
    other = warp(texture, translation(4.0, 0.0))
    np.testing.assert_array_equal(est.prepared(other), est.prepare(other))
    assert est.prepared(other) is not est.prepared(other)  # never estimated: made each time
    est.reset()
    assert est.prepared(frame) is not est.prepared(frame)  # reset forgets it


def test_grey_and_bgra_frames_are_accepted(texture: np.ndarray) -> None:
    truth = translation(-7.0, 4.0)
    moved = warp(texture, truth)
    for convert in (cv2.COLOR_BGR2GRAY, cv2.COLOR_BGR2BGRA):
        est = make_estimator("lk-affine")
        est.estimate(cv2.cvtColor(texture, convert))
        motion = est.estimate(cv2.cvtColor(moved, convert))
        assert motion.ok
        assert grid_error(motion.matrix, truth, W, H) < 1.0


# ----------------------------------------------------------------------------- failures


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_first_frame_is_not_an_estimate(method: str, texture: np.ndarray) -> None:
    motion = make_estimator(method).estimate(texture)
    assert isinstance(motion, CameraMotion)
    assert motion.ok is False
    assert motion.reason == "first frame"
    np.testing.assert_array_equal(motion.matrix, np.eye(3))


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_uniform_grey_frames_fail_with_too_few(method: str) -> None:
    grey = np.full((H, W, 3), 128, np.uint8)
    est = make_estimator(method)
    est.estimate(grey)
    motion = est.estimate(grey.copy())
    assert motion.ok is False
    assert "too few" in motion.reason
    np.testing.assert_array_equal(motion.matrix, np.eye(3))


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_uniform_grey_after_texture_fails_and_estimator_recovers(method: str, texture: np.ndarray) -> None:
    est = make_estimator(method)
    est.estimate(texture)
    bad = est.estimate(np.full((H, W, 3), 128, np.uint8))
    assert not bad.ok
    # textured frames after the blank one are estimated again
    est.estimate(texture)
    good = est.estimate(warp(texture, translation(6.0, 2.0)))
    assert good.ok


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_overexposed_uniform_frame_fails(method: str, texture: np.ndarray) -> None:
    est = make_estimator(method)
    est.estimate(texture)
    motion = est.estimate(np.full((H, W, 3), 250, np.uint8))
    assert motion.ok is False
    np.testing.assert_array_equal(motion.matrix, np.eye(3))


@pytest.mark.parametrize(
    ("lift", "expect_ok"),
    [(100, True), (150, False)],
    ids=["bright-but-below-limit", "over-exposed"],
)
@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_overexposed_textured_frame_fails_with_reason(
    method: str, lift: int, expect_ok: bool, texture: np.ndarray
) -> None:
    # brightened texture: most pixels saturate but corners remain in the darker parts
    bright = cv2.add(texture, np.full_like(texture, lift))
    est = make_estimator(method)
    assert (bright.mean() > est.overexposed) is not expect_ok
    est.estimate(bright)
    motion = est.estimate(warp(bright, translation(4.0, 0.0)))
    assert motion.ok is expect_ok, motion.reason
    if not expect_ok:
        assert "over-exposed" in motion.reason
        np.testing.assert_array_equal(motion.matrix, np.eye(3))


def test_none_gives_identity_always(texture: np.ndarray) -> None:
    est = make_estimator("none")
    assert isinstance(est, IdentityEstimator)
    for frame in (texture, warp(texture, translation(20.0, 10.0)), np.zeros((10, 10), np.uint8)):
        motion = est.estimate(frame)
        assert motion.ok
        np.testing.assert_array_equal(motion.matrix, np.eye(3))


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((H, W, 3), np.float32),
        np.zeros((H, W, 3), np.uint16),
        np.zeros((H, W, 2), np.uint8),
        np.zeros((H, W, 3, 1), np.uint8),
        np.zeros(W, np.uint8),
        [[0, 0], [0, 0]],
    ],
    ids=["float32", "uint16", "two-channels", "four-dims", "one-dim", "list"],
)
@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
def test_bad_frame_raises_input_error(method: str, frame: object) -> None:
    with pytest.raises(tracker.InputError):
        make_estimator(method).estimate(frame)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", ["bogus", "lk", "orb-affine-x", "LK-AFFINE", "sift-affine", ""])
def test_unknown_method_raises_config_error(method: str) -> None:
    with pytest.raises(tracker.ConfigError):
        make_estimator(method)


def test_make_estimator_types() -> None:
    assert isinstance(make_estimator("lk-affine"), LKEstimator)
    assert isinstance(make_estimator("lk-homography"), LKEstimator)
    assert isinstance(make_estimator("orb-affine"), ORBEstimator)
    assert make_estimator("orb-homography").model == "homography"
    assert make_estimator("lk-affine").model == "affine"
    a, b = make_estimator("lk-affine"), make_estimator("lk-affine")
    assert a is not b


@pytest.mark.parametrize(
    "kwargs",
    [{"model": "similarity"}, {"work_width": -1}, {"min_inliers": 2}, {"ransac_px": 0.0}],
    ids=["bad-model", "negative-width", "two-inliers", "zero-ransac"],
)
def test_bad_estimator_options_raise_config_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(tracker.ConfigError):
        LKEstimator(**kwargs)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- real frames


def real_frames(seq: str) -> list[np.ndarray]:
    folder = MOT17_MINI / seq / "img1"
    if not folder.is_dir():
        pytest.skip(f"reference frames not available: {folder} is absent")
    paths = sorted(folder.glob("*.jpg"))
    if len(paths) < 2:
        pytest.skip(f"fewer than two frames in {folder}")
    frames = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in paths]
    assert all(f is not None for f in frames)
    return frames  # type: ignore[return-value]


@pytest.mark.parametrize("method", ESTIMATING, ids=ESTIMATING)
@pytest.mark.parametrize("seq", REAL_SEQUENCES, ids=REAL_SEQUENCES)
def test_real_frame_known_warp_is_recovered(seq: str, method: str) -> None:
    frame = real_frames(seq)[0]
    h, w = frame.shape[:2]
    truth = translation(0.01 * w, -0.01 * h) @ about_centre(angle_deg=1.0, scale=1.01, w=w, h=h)
    est = make_estimator(method)
    est.estimate(frame)
    motion = est.estimate(warp(frame, truth))
    assert motion.ok, motion.reason
    tol = tolerance(method, w)
    assert grid_error(motion.matrix, truth, w, h) < tol


def central_mad(a: np.ndarray, b: np.ndarray) -> float:
    h, w = a.shape[:2]
    sl = (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4))
    return float(np.abs(a[sl].astype(np.float64) - b[sl].astype(np.float64)).mean())


@pytest.mark.parametrize("seq", REAL_SEQUENCES, ids=REAL_SEQUENCES)
def test_real_consecutive_frames_are_aligned_by_the_estimate(seq: str) -> None:
    frames = real_frames(seq)
    est = make_estimator("lk-affine")
    assert est.estimate(frames[0]).reason == "first frame"
    for k in range(1, len(frames)):
        motion = est.estimate(frames[k])
        assert motion.ok, f"frame {k}: {motion.reason}"
        prev = cv2.cvtColor(frames[k - 1], cv2.COLOR_BGR2GRAY)
        cur = cv2.cvtColor(frames[k], cv2.COLOR_BGR2GRAY)
        h, w = cur.shape
        aligned = cv2.warpAffine(prev, motion.matrix[:2], (w, h))
        assert central_mad(aligned, cur) < central_mad(prev, cur), f"frame {k}"


def test_prepared_finds_a_frame_estimated_a_few_frames_back_and_changes_nothing(texture: np.ndarray) -> None:
    """Where the motion is estimated ahead on another thread, loop closing asks for an earlier frame."""
    frames = [warp(texture, translation(-3.0 * k, 1.0 * k)) for k in range(6)]
    est = make_estimator("lk-affine", work_width=320)
    plain = make_estimator("lk-affine", work_width=320)
    greys = []
    for f in frames[:4]:
        est.estimate(f)
        greys.append(est.prepared(f))
        plain.estimate(f)
    assert est.prepared(frames[1]) is greys[1]  # three frames back: still the image estimate() made
    small = cv2.resize(frames[5], (160, 90))
    np.testing.assert_array_equal(est.prepared(small), est.prepare(small))  # made, not found
    est.prepared(small)  # a frame of another size: the estimator's own scale stays as it was
    for f in frames[4:]:
        np.testing.assert_array_equal(est.estimate(f).matrix, plain.estimate(f).matrix)
