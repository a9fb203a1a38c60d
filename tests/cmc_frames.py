"""Synthetic frames and warps shared by the camera-motion tests (tests/tracker/test_cmc*.py)."""

from __future__ import annotations

import cv2
import numpy as np

W, H = 1280, 720
# mean grid error allowed, in full-resolution pixels of a frame up to 1280 wide (wider frames
# scale it: the estimators work on a 640-wide copy)
TOLERANCE = {"lk": 0.5, "orb": 1.5}


def tolerance(method: str, width: int) -> float:
    return TOLERANCE[method.split("-")[0]] * max(1.0, width / W)


def textured_image(seed: int, w: int = W, h: int = H) -> np.ndarray:
    """Smoothed random noise with random filled rectangles and circles, BGR uint8."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 3)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    for _ in range(150):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        if rng.random() < 0.5:
            x, y = (int(v) for v in rng.integers(0, (w, h)))
            dx, dy = (int(v) for v in rng.integers(10, 80, 2))
            cv2.rectangle(img, (x, y), (x + dx, y + dy), colour, -1)
        else:
            x, y = (int(v) for v in rng.integers(0, (w, h)))
            cv2.circle(img, (x, y), int(rng.integers(5, 40)), colour, -1)
    return img


def translation(tx: float, ty: float) -> np.ndarray:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def about_centre(angle_deg: float = 0.0, scale: float = 1.0, w: int = W, h: int = H) -> np.ndarray:
    return np.vstack([cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, scale), [0.0, 0.0, 1.0]])


def mild_homography(w: int = W, h: int = H) -> np.ndarray:
    # a slight perspective tilt (about 2 % across the image) plus a small translation
    return translation(4.0, 2.0) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [16.0 / w**2, 8.0 / h**2 / 2, 1.0]]
    )


def warp(img: np.ndarray, m: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    if np.allclose(m[2], [0.0, 0.0, 1.0]):
        return cv2.warpAffine(img, m[:2], (w, h), borderMode=cv2.BORDER_REFLECT)
    return cv2.warpPerspective(img, m, (w, h), borderMode=cv2.BORDER_REFLECT)


def map_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.c_[pts, np.ones(len(pts))] @ m.T
    return q[:, :2] / q[:, 2:]


def grid(w: int, h: int, margin: float = 0.1) -> np.ndarray:
    gx, gy = np.meshgrid(
        np.linspace(margin * w, (1 - margin) * w, 9), np.linspace(margin * h, (1 - margin) * h, 6)
    )
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def grid_error(estimate: np.ndarray, truth: np.ndarray, w: int, h: int) -> float:
    pts = grid(w, h)
    return float(np.linalg.norm(map_points(estimate, pts) - map_points(truth, pts), axis=1).mean())
