"""A loop closure refined on the images: the keyframe warped by its feature fit, then optical flow.

ORB features are found on a small image (about 320 pixels wide) and their positions are coarse; on a
partial overlap the similarity fitted to them extrapolates that noise over the frame. Measured against the
true motion on 152 accepted closures of both vine varieties, the feature fit was off by 3.2 px (median) and
15 px (p95) in 1280-pixel frames, while the true transforms between those views were similarities to
1e-5 px: the model was right, the correspondences were not. So the closure is refined as a direct
(image-to-image) method would: the keyframe's stored thumbnail is warped into the frame by the feature
fit, Shi-Tomasi corners of the warped image are tracked into the frame by Lucas-Kanade optical flow (the
residual motion is a few pixels, where the flow is sub-pixel accurate), checked forward and back, and a
similarity is fitted to them. A closure whose warped keyframe does not line up with the frame gets no
refinement (and the caller rejects it): the image confirms it, or it is not taken.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["decode_thumbnail", "encode_thumbnail", "refine_closure"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

_WIN = (15, 15)
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)


def encode_thumbnail(gray: Image) -> NDArray[np.uint8]:
    """A keyframe's grey thumbnail as JPEG bytes (about 12 KB at 320x180 of a vineyard, against 58 KB raw)."""
    ok, buf = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return np.asarray(buf, np.uint8) if ok else np.zeros(0, np.uint8)


def decode_thumbnail(data: NDArray[np.uint8]) -> Image | None:
    """The grey thumbnail back from :func:`encode_thumbnail`'s bytes (None: none was kept)."""
    if not len(data):
        return None
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    return None if img is None else np.asarray(img, np.uint8)


def refine_closure(
    key: Image,
    key_scale: float,
    gray: Image,
    scale: float,
    measured: FloatArray,
    min_points: int = 30,
    fb_px: float = 0.5,
    ransac_px: float = 0.75,
) -> tuple[FloatArray, int, float] | None:
    """Refine a closure's keyframe -> frame similarity on the two images.

    Args:
        key: The keyframe's grey thumbnail.
        key_scale: Factor from its pixels to full-resolution ones.
        gray: The frame's grey image (at about the thumbnail's resolution).
        scale: Factor from its pixels to full-resolution ones.
        measured: 3x3 keyframe -> frame transform in full-resolution pixels (the feature fit).
        min_points: Flow correspondences (RANSAC inliers) the refinement needs.
        fb_px: Largest forward-backward flow disagreement of a kept point, in ``gray``'s pixels.
        ransac_px: RANSAC threshold of the fit, in ``gray``'s pixels.

    Returns:
        The refined 3x3 transform (full-resolution pixels), its inliers, and how far it moved the
        feature fit (mean over the frame, full-resolution pixels); None where the warped keyframe does
        not line up with the frame.
    """
    s_key = np.diag([key_scale, key_scale, 1.0])
    s_frame_inv = np.diag([1.0 / scale, 1.0 / scale, 1.0])
    warp = s_frame_inv @ measured @ s_key  # keyframe thumbnail pixels -> frame image pixels
    h, w = gray.shape[:2]
    warped = np.asarray(cv2.warpAffine(key, warp[:2], (w, h), flags=cv2.INTER_LINEAR), np.uint8)
    valid = np.asarray(
        cv2.warpAffine(np.full(key.shape[:2], 255, np.uint8), warp[:2], (w, h), flags=cv2.INTER_NEAREST),
        np.uint8,
    )
    valid = np.asarray(cv2.erode(valid, np.ones((_WIN[1], _WIN[0]), np.uint8)), np.uint8)
    if int(np.count_nonzero(valid)) < min_points * 25:
        return None
    pts = cv2.goodFeaturesToTrack(warped, maxCorners=300, qualityLevel=0.01, minDistance=5, mask=valid)
    if pts is None or len(pts) < min_points:
        return None
    pts = np.asarray(pts, np.float32)
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(
        warped, gray, pts, None, winSize=_WIN, maxLevel=2, criteria=_CRITERIA
    )
    back, st2, _ = cv2.calcOpticalFlowPyrLK(
        gray, warped, nxt, None, winSize=_WIN, maxLevel=2, criteria=_CRITERIA
    )
    good = (st.ravel() == 1) & (st2.ravel() == 1)
    good &= np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < fb_px
    if int(good.sum()) < min_points:
        return None
    src, dst = pts[good].reshape(-1, 2), nxt[good].reshape(-1, 2)
    m, inl = cv2.estimateAffinePartial2D(
        src,
        dst,
        method=cv2.RANSAC,
        ransacReprojThreshold=ransac_px,
        maxIters=1000,
        confidence=0.999,
        refineIters=10,
    )
    if m is None or inl is None or not np.all(np.isfinite(m)) or int(inl.sum()) < min_points:
        return None
    residual = np.vstack([m, [0.0, 0.0, 1.0]])  # warped keyframe -> frame, in the frame image's pixels
    refined = np.linalg.inv(s_frame_inv) @ residual @ warp @ np.linalg.inv(s_key)
    grid = np.stack(np.meshgrid(np.linspace(0, w, 5), np.linspace(0, h, 5)), axis=-1).reshape(-1, 2)
    moved = float(np.mean(np.linalg.norm(grid @ residual[:2, :2].T + residual[:2, 2] - grid, axis=1)) * scale)
    return refined, int(inl.sum()), moved
