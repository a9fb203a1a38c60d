"""A loop closure refined on the two images: a coarse feature fit made exact, a wrong one refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.closerefine import decode_thumbnail, encode_thumbnail, refine_closure

W, H = 320, 180  # the thumbnails' size (a 1280x720 frame at the loop closer's resolution)
SCALE = 4.0  # thumbnail pixels -> full-resolution pixels


def _canopy(seed: int, width: int, height: int) -> np.ndarray:
    """Leaf-like texture: coarse blobs and fine grain."""
    rng = np.random.default_rng(seed)
    coarse = cv2.resize(
        rng.normal(0, 1, (height // 12 + 2, width // 12 + 2)).astype(np.float32), (width, height)
    )
    fine = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 1.0)
    return np.asarray(np.clip(110 + 35 * coarse + 40 * fine, 0, 255), np.uint8)


def _similarity(angle_deg: float, scale: float, tx: float, ty: float) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    return np.array(
        [[scale * np.cos(a), -scale * np.sin(a), tx], [scale * np.sin(a), scale * np.cos(a), ty], [0, 0, 1.0]]
    )


def _pair(truth_thumb: np.ndarray, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A keyframe thumbnail and the frame that sees it through ``truth_thumb`` (thumbnail pixels)."""
    scene = _canopy(seed, W + 120, H + 80)
    key = np.ascontiguousarray(scene[40 : 40 + H, 60 : 60 + W])
    # the frame: the same scene, moved by truth_thumb about the keyframe's pixels
    to_scene = np.array([[1.0, 0, 60], [0, 1.0, 40], [0, 0, 1]])
    frame_from_scene = truth_thumb @ np.linalg.inv(to_scene)
    frame = cv2.warpAffine(scene, frame_from_scene[:2], (W, H), flags=cv2.INTER_LINEAR)
    return key, np.asarray(frame, np.uint8)


def _full(m_thumb: np.ndarray) -> np.ndarray:
    s = np.diag([SCALE, SCALE, 1.0])
    return np.asarray(s @ m_thumb @ np.linalg.inv(s))


def _error_px(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance over a full-resolution frame grid between where ``a`` and ``b`` put its points."""
    gx, gy = np.meshgrid(np.linspace(0, W * SCALE, 9), np.linspace(0, H * SCALE, 5))
    g = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)
    return float(np.mean(np.linalg.norm((g @ a.T)[:, :2] - (g @ b.T)[:, :2], axis=1)))


@pytest.mark.parametrize(
    ("name", "truth", "coarse_error"),
    [
        ("a shift, the fit 3 px off", _similarity(0.0, 1.0, 18.0, -7.0), _similarity(0.0, 1.0, 0.8, 0.5)),
        ("a zoom and a roll", _similarity(2.0, 1.08, -10.0, 6.0), _similarity(-0.4, 1.01, -0.6, 0.9)),
        ("half the view", _similarity(0.0, 1.0, 150.0, 20.0), _similarity(0.3, 0.995, 0.7, -0.7)),
    ],
)
def test_a_coarse_feature_fit_is_made_exact(name: str, truth: np.ndarray, coarse_error: np.ndarray) -> None:
    key, frame = _pair(truth)
    measured = _full(coarse_error @ truth)  # the feature fit: close to the truth, not on it
    before = _error_px(measured, _full(truth))
    out = refine_closure(key, SCALE, frame, SCALE, measured)
    assert out is not None, name
    refined, inliers, _moved = out
    assert inliers >= 30
    assert before > 2.0
    assert _error_px(refined, _full(truth)) < 0.6, name


def test_a_fit_off_by_a_bunch_spacing_is_not_confirmed() -> None:
    truth = _similarity(0.0, 1.0, 10.0, 0.0)
    key, frame = _pair(truth)
    wrong = _full(_similarity(0.0, 1.0, 37.5, 0.0) @ truth)  # 150 px at full resolution
    assert refine_closure(key, SCALE, frame, SCALE, wrong) is None


def test_a_frame_of_another_place_is_not_confirmed() -> None:
    truth = _similarity(0.0, 1.0, 5.0, 3.0)
    key, _ = _pair(truth, seed=5)
    _, elsewhere = _pair(truth, seed=11)
    assert refine_closure(key, SCALE, elsewhere, SCALE, _full(truth)) is None


def test_a_view_outside_the_frame_is_not_confirmed() -> None:
    key, frame = _pair(np.eye(3))
    gone = _full(_similarity(0.0, 1.0, 400.0, 0.0))  # the keyframe lands beside the frame
    assert refine_closure(key, SCALE, frame, SCALE, gone) is None


def test_the_thumbnail_survives_its_jpeg_bytes() -> None:
    key = _canopy(2, W, H)
    data = encode_thumbnail(key)
    back = decode_thumbnail(data)
    assert back is not None and back.shape == key.shape
    assert data.nbytes < key.nbytes / 2
    assert float(np.mean(np.abs(back.astype(float) - key))) < 4.0
    assert decode_thumbnail(np.zeros(0, np.uint8)) is None
