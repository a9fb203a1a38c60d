"""Tests for tracker.kalman: the velocity-free box Kalman filter driven by camera motion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker import BoxKalmanFilter, InputError
from tracker.kalman import transform_centres

PAPER_SIGMA_Q = 0.05
PAPER_SIGMA_R = 0.00625

BOXES = np.array(
    [
        [100.0, 200.0, 40.0, 60.0],
        [640.5, 360.25, 80.0, 120.0],
        [5.0, 700.0, 12.5, 9.75],
    ]
)


def translation(tx: float, ty: float) -> np.ndarray:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def zoom_about(cx: float, cy: float, s: float) -> np.ndarray:
    """Scale by ``s`` about the point (cx, cy)."""
    return translation(cx, cy) @ np.diag([s, s, 1.0]) @ translation(-cx, -cy)


def filter_with(boxes: np.ndarray, dt: float = 1 / 30, **kw: float) -> BoxKalmanFilter:
    kf = BoxKalmanFilter(**kw)
    kf.add(boxes, dt)
    return kf


# ----------------------------------------------------------------------------- construction


def test_add_starts_tracks_at_measurement_with_covariance_r() -> None:
    dt = 1 / 30
    kf = filter_with(BOXES, dt, sigma_q=PAPER_SIGMA_Q, sigma_r=PAPER_SIGMA_R)
    assert len(kf) == 3
    np.testing.assert_array_equal(kf.x, BOXES)
    for p in kf.p:
        np.testing.assert_allclose(p, np.eye(4) * PAPER_SIGMA_R**2 * dt)


@pytest.mark.parametrize(
    ("sigma_q", "sigma_r"),
    [(0.0, 0.1), (0.1, 0.0), (-0.05, 0.1), (0.05, -1.0)],
    ids=["zero-q", "zero-r", "negative-q", "negative-r"],
)
def test_non_positive_noise_is_rejected(sigma_q: float, sigma_r: float) -> None:
    with pytest.raises(InputError):
        BoxKalmanFilter(sigma_q=sigma_q, sigma_r=sigma_r)


def test_keep_drops_rows_of_state_and_covariance() -> None:
    kf = filter_with(BOXES)
    kf.p[1] *= 7.0
    kf.keep(np.array([False, True, True]))
    assert len(kf) == 2
    np.testing.assert_array_equal(kf.x, BOXES[1:])
    np.testing.assert_allclose(kf.p[0], kf.r(1 / 30) * 7.0)


# ----------------------------------------------------------------------------- noise matrices


@pytest.mark.parametrize("dt", [1 / 30, 1 / 10], ids=["30fps", "10fps"])
def test_q_and_r_are_sigma_squared_times_dt(dt: float) -> None:
    kf = BoxKalmanFilter(sigma_q=PAPER_SIGMA_Q, sigma_r=PAPER_SIGMA_R)
    np.testing.assert_allclose(kf.q(dt), np.eye(4) * PAPER_SIGMA_Q**2 * dt, rtol=1e-12)
    np.testing.assert_allclose(kf.r(dt), np.eye(4) * PAPER_SIGMA_R**2 * dt, rtol=1e-12)
    # the ratio between the two rates is the ratio of the time steps
    np.testing.assert_allclose(np.diag(kf.q(1 / 10)) / np.diag(kf.q(1 / 30)), 3.0, rtol=1e-12)
    np.testing.assert_allclose(np.diag(kf.r(1 / 10)) / np.diag(kf.r(1 / 30)), 3.0, rtol=1e-12)
    # off-diagonal terms are exactly zero
    off = ~np.eye(4, dtype=bool)
    assert np.all(kf.q(dt)[off] == 0.0)
    assert np.all(kf.r(dt)[off] == 0.0)


# ----------------------------------------------------------------------------- predict


@pytest.mark.parametrize(
    ("tx", "ty"),
    [(0.0, 0.0), (12.0, -7.0), (-31.5, 0.25), (0.0, 300.0)],
    ids=["zero", "small", "fractional", "large-vertical"],
)
@pytest.mark.parametrize("scale_size", [False, True], ids=["fixed-size", "scaled-size"])
def test_predict_translation_moves_centres_and_keeps_size(tx: float, ty: float, scale_size: bool) -> None:
    kf = filter_with(BOXES)
    kf.predict(translation(tx, ty), 1 / 30, scale_size=scale_size)
    np.testing.assert_allclose(kf.x[:, 0], BOXES[:, 0] + tx, atol=1e-12)
    np.testing.assert_allclose(kf.x[:, 1], BOXES[:, 1] + ty, atol=1e-12)
    # a translation has unit local scale, so sizes stay whatever scale_size says
    np.testing.assert_allclose(kf.x[:, 2:], BOXES[:, 2:], atol=1e-12)


@pytest.mark.parametrize("s", [1.02, 0.97, 1.5], ids=["zoom-in-2pct", "zoom-out-3pct", "zoom-in-50pct"])
def test_predict_zoom_scales_size_only_when_asked(s: float) -> None:
    centre = (640.0, 360.0)
    m = zoom_about(*centre, s)
    expected_centres = (BOXES[:, :2] - centre) * s + centre

    scaled = filter_with(BOXES)
    scaled.predict(m, 1 / 30, scale_size=True)
    np.testing.assert_allclose(scaled.x[:, :2], expected_centres, atol=1e-9)
    np.testing.assert_allclose(scaled.x[:, 2:], BOXES[:, 2:] * s, rtol=1e-12)

    fixed = filter_with(BOXES)
    fixed.predict(m, 1 / 30, scale_size=False)
    np.testing.assert_allclose(fixed.x[:, :2], expected_centres, atol=1e-9)
    np.testing.assert_allclose(fixed.x[:, 2:], BOXES[:, 2:], rtol=1e-12)


def test_predict_zoom_carries_covariance_with_the_jacobian() -> None:
    s, dt = 1.02, 1 / 30
    kf = filter_with(BOXES[:1], dt)
    p0 = kf.p[0].copy()
    kf.predict(zoom_about(0.0, 0.0, s), dt, scale_size=True)
    # J = s * I for a pure zoom with the size scaled too, so P' = s^2 P + Q
    np.testing.assert_allclose(kf.p[0], s**2 * p0 + kf.q(dt), rtol=1e-12)


@pytest.mark.parametrize("dt", [1 / 30, 1 / 10, 0.5], ids=["30fps", "10fps", "2fps"])
def test_covariance_grows_by_q_under_identity(dt: float) -> None:
    kf = filter_with(BOXES, dt, sigma_q=PAPER_SIGMA_Q, sigma_r=PAPER_SIGMA_R)
    p = kf.p.copy()
    x = kf.x.copy()
    for step in range(1, 4):
        kf.predict(np.eye(3), dt, scale_size=False)
        np.testing.assert_allclose(kf.p, p + step * PAPER_SIGMA_Q**2 * dt * np.eye(4), rtol=1e-12)
    np.testing.assert_array_equal(kf.x, x)


def test_predict_on_empty_filter_is_a_no_op() -> None:
    kf = BoxKalmanFilter()
    kf.predict(translation(5, 5), 1 / 30, scale_size=True)
    assert len(kf) == 0
    assert kf.x.shape == (0, 4)
    assert kf.p.shape == (0, 4, 4)


def test_predict_rotation_rotates_covariance() -> None:
    theta = np.deg2rad(90.0)
    rot = np.array(
        [[np.cos(theta), -np.sin(theta), 0.0], [np.sin(theta), np.cos(theta), 0.0], [0.0, 0.0, 1.0]]
    )
    kf = filter_with(BOXES[:1])
    kf.p[0] = np.diag([4.0, 1.0, 2.0, 3.0])
    kf.predict(rot, 1.0, scale_size=False)
    # a quarter turn swaps the x and y variances of the centre; w and h keep theirs
    np.testing.assert_allclose(np.diag(kf.p[0]), np.array([1.0, 4.0, 2.0, 3.0]) + kf.sigma_q**2, atol=1e-12)


# ----------------------------------------------------------------------------- update


@pytest.mark.parametrize(
    ("p_var", "r_var"),
    [(1.0, 1.0), (9.0, 1.0), (0.01, 4.0), (2.5, 0.5)],
    ids=["equal", "uncertain-state", "certain-state", "mixed"],
)
def test_update_matches_closed_form_for_diagonal_case(p_var: float, r_var: float) -> None:
    dt = 1.0
    kf = BoxKalmanFilter(sigma_q=0.1, sigma_r=np.sqrt(r_var / dt))
    x0 = np.array([[100.0, 50.0, 20.0, 30.0]])
    z = np.array([[110.0, 44.0, 26.0, 27.0]])
    kf.add(x0, dt)
    kf.p[0] = np.eye(4) * p_var
    kf.update(np.array([0]), z, dt)
    gain = p_var / (p_var + r_var)
    np.testing.assert_allclose(kf.x[0], x0[0] + gain * (z[0] - x0[0]), rtol=1e-12)
    np.testing.assert_allclose(kf.p[0], np.eye(4) * (1.0 - gain) * p_var, rtol=1e-12)
    # the state lies between prediction and measurement, nearer the less uncertain one
    assert np.all(np.abs(kf.x[0] - z[0]) <= np.abs(x0[0] - z[0]) + 1e-12)
    if p_var > r_var:
        assert np.all(np.abs(kf.x[0] - z[0]) < np.abs(kf.x[0] - x0[0]))


def test_update_with_per_component_variances() -> None:
    dt = 1 / 10
    kf = BoxKalmanFilter(sigma_q=0.05, sigma_r=2.0)
    x0 = np.array([[10.0, 20.0, 30.0, 40.0]])
    z = np.array([[14.0, 16.0, 33.0, 35.0]])
    kf.add(x0, dt)
    variances = np.array([0.1, 1.0, 10.0, 100.0])
    kf.p[0] = np.diag(variances)
    kf.update(np.array([0]), z, dt)
    r = kf.sigma_r**2 * dt
    gains = variances / (variances + r)
    np.testing.assert_allclose(kf.x[0], x0[0] + gains * (z[0] - x0[0]), rtol=1e-12)
    np.testing.assert_allclose(np.diag(kf.p[0]), (1 - gains) * variances, rtol=1e-12)


def test_update_touches_only_the_given_rows() -> None:
    kf = filter_with(BOXES, 1.0, sigma_q=1.0, sigma_r=1.0)
    x_before, p_before = kf.x.copy(), kf.p.copy()
    z = BOXES[[2, 0]] + 10.0
    kf.update(np.array([2, 0]), z, 1.0)
    np.testing.assert_array_equal(kf.x[1], x_before[1])
    np.testing.assert_array_equal(kf.p[1], p_before[1])
    # P = R = 1 so the gain is 1/2 for each updated row, paired in the given order
    np.testing.assert_allclose(kf.x[2], x_before[2] + 5.0)
    np.testing.assert_allclose(kf.x[0], x_before[0] + 5.0)


def test_update_with_no_rows_is_a_no_op() -> None:
    kf = filter_with(BOXES)
    x, p = kf.x.copy(), kf.p.copy()
    kf.update(np.zeros(0, np.intp), np.zeros((0, 4)), 1 / 30)
    np.testing.assert_array_equal(kf.x, x)
    np.testing.assert_array_equal(kf.p, p)


def test_state_stays_float_after_fractional_updates() -> None:
    rng = np.random.default_rng(3)
    dt = 1 / 30
    kf = BoxKalmanFilter(sigma_q=PAPER_SIGMA_Q, sigma_r=PAPER_SIGMA_R)
    kf.add(np.array([[100.3, 200.7, 40.1, 60.9]]), dt)
    for _ in range(10):
        kf.predict(translation(0.37, -0.61), dt, scale_size=True)
        z = kf.x + rng.uniform(-0.45, 0.45, size=(1, 4))
        kf.update(np.array([0]), z, dt)
    assert kf.x.dtype == np.float64
    assert kf.p.dtype == np.float64
    frac = np.abs(kf.x - np.round(kf.x))
    # with ten random sub-pixel updates no component is a whole number
    assert np.all(frac > 1e-6)


def test_update_keeps_sizes_positive() -> None:
    kf = BoxKalmanFilter(sigma_q=1.0, sigma_r=1e-6)
    kf.add(np.array([[50.0, 50.0, 10.0, 10.0]]), 1.0)
    kf.p[0] = np.eye(4) * 100.0
    kf.update(np.array([0]), np.array([[50.0, 50.0, -5.0, -5.0]]), 1.0)
    assert np.all(kf.x[0, 2:] > 0.0)


def test_shift_moves_only_selected_centres() -> None:
    kf = filter_with(BOXES)
    kf.shift(np.array([1]), np.array([2.5, -1.25]))
    np.testing.assert_allclose(kf.x[1], BOXES[1] + [2.5, -1.25, 0.0, 0.0])
    np.testing.assert_array_equal(kf.x[[0, 2]], BOXES[[0, 2]])


# ----------------------------------------------------------------------------- transform_centres

HOMOGRAPHIES = {
    "mild-perspective": np.array([[1.01, 0.02, 5.0], [-0.015, 0.99, -3.0], [2e-5, -1e-5, 1.0]]),
    "stronger-perspective": np.array([[0.98, -0.05, 12.0], [0.04, 1.03, 7.0], [1e-4, 2e-4, 1.0]]),
    "scaled-h22": 2.0 * np.array([[1.0, 0.0, 3.0], [0.0, 1.0, -4.0], [1e-5, 1e-5, 1.0]]),
    "affine": np.array([[1.02, 0.01, 5.0], [-0.01, 0.99, 2.0], [0.0, 0.0, 1.0]]),
    "affine-not-normalised": np.array([[2.04, 0.02, 10.0], [-0.02, 1.98, 4.0], [0.0, 0.0, 2.0]]),
}
CENTRES = np.array([[0.0, 0.0], [100.0, 200.0], [640.5, 360.25], [1279.0, 719.0], [37.3, 611.9]])


@pytest.mark.parametrize("name", list(HOMOGRAPHIES), ids=list(HOMOGRAPHIES))
def test_transform_centres_matches_perspective_transform(name: str) -> None:
    h = HOMOGRAPHIES[name]
    out, jac = transform_centres(h, CENTRES)
    ref = cv2.perspectiveTransform(CENTRES.reshape(-1, 1, 2), h).reshape(-1, 2)
    np.testing.assert_allclose(out, ref, atol=1e-7)
    assert jac.shape == (len(CENTRES), 2, 2)


@pytest.mark.parametrize("name", list(HOMOGRAPHIES), ids=list(HOMOGRAPHIES))
def test_transform_centres_jacobian_matches_finite_differences(name: str) -> None:
    h = HOMOGRAPHIES[name]
    _, jac = transform_centres(h, CENTRES)
    eps = 1e-4
    for k in range(2):
        step = np.zeros(2)
        step[k] = eps
        plus, _ = transform_centres(h, CENTRES + step)
        minus, _ = transform_centres(h, CENTRES - step)
        np.testing.assert_allclose(jac[:, :, k], (plus - minus) / (2 * eps), rtol=1e-6, atol=1e-8)


def test_predict_with_homography_moves_centres_like_opencv() -> None:
    h = HOMOGRAPHIES["mild-perspective"]
    kf = filter_with(BOXES)
    kf.predict(h, 1 / 30, scale_size=True)
    ref = cv2.perspectiveTransform(BOXES[:, None, :2].copy(), h).reshape(-1, 2)
    np.testing.assert_allclose(kf.x[:, :2], ref, atol=1e-7)
    _, jac = transform_centres(h, BOXES[:, :2])
    s = np.sqrt(np.abs(np.linalg.det(jac)))
    np.testing.assert_allclose(kf.x[:, 2:], BOXES[:, 2:] * s[:, None], rtol=1e-12)
