"""Camera motion on frames too small or too flat for features: a failed estimate, never an exception.

A recording of 1x1 PNG frames made the ORB retry raise ``cv2.error (-215) inv_scale_x > 0`` (its pyramid
cannot shrink a one-pixel side). Every estimator, with and without a retry, on every size and content here
must fall back as any failed estimate does (the identity, ``ok`` False, a reason), and still succeed on
a textured frame of a normal size afterwards.
"""

from __future__ import annotations

import numpy as np
import pytest
from cmc_frames import textured_image, translation, warp

from tracker import make_estimator
from tracker.cmc import CMC_METHODS

SIZES = [(1, 1), (1, 2), (2, 1), (2, 2), (3, 3), (8, 8), (1, 8), (8, 1), (16, 16), (40, 40), (62, 62),
         (2, 1300), (1300, 2), (1, 700)]  # fmt: skip
CONTENTS = ["uniform", "noise", "bgr", "bgra", "gradient"]
ESTIMATORS = [(m, r) for m in CMC_METHODS for r in ("none", "orb-affine", "lk-affine") if r != m]


def _frame(h: int, w: int, content: str, i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    if content == "uniform":
        return np.full((h, w), 128, np.uint8)
    if content == "noise":
        return rng.integers(0, 256, (h, w), dtype=np.uint8)
    if content in ("bgr", "bgra"):
        return rng.integers(0, 256, (h, w, 3 if content == "bgr" else 4), dtype=np.uint8)
    return np.roll(np.tile((np.arange(w) * 7 % 256).astype(np.uint8), (h, 1)), i, axis=1)


@pytest.mark.parametrize(("method", "retry"), ESTIMATORS, ids=[f"{m}+{r}" for m, r in ESTIMATORS])
def test_tiny_and_flat_frames_fall_back(method: str, retry: str) -> None:
    est = make_estimator(method, retry=retry)
    for h, w in SIZES:
        for content in CONTENTS:
            for i in range(3):
                motion = est.estimate(_frame(h, w, content, i))
                if method != "none":
                    assert not motion.ok, (h, w, content, motion.reason)
                    assert np.array_equal(motion.matrix, np.eye(3))
                    assert motion.reason
    # and a normal textured pair afterwards is still estimated
    texture = textured_image(seed=5)
    est.estimate(texture)
    motion = est.estimate(warp(texture, translation(6.0, -4.0)))
    assert motion.ok, motion.reason


@pytest.mark.parametrize("method", [m for m in CMC_METHODS if m != "none"])
def test_a_uniform_frame_of_normal_size_falls_back(method: str) -> None:
    est = make_estimator(method, retry="orb-affine" if method.startswith("lk") else "lk-affine")
    flat = np.full((480, 640, 3), 90, np.uint8)
    motions = [est.estimate(flat) for _ in range(3)]
    assert not any(m.ok for m in motions), [m.reason for m in motions]
