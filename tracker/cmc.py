"""Camera-motion estimation between consecutive frames.

Each estimator takes frames one at a time and returns the transform that carries pixel
coordinates of the previous frame into the current one, as a 3x3 matrix in full-resolution
pixels, plus whether the estimate succeeded and, when it did not, why (too few corners or
inliers, an over-exposed frame). The tracker decides what to use instead on failure.

Variants (the paper's Table 3):

- ``lk-affine`` (the default): Shi-Tomasi corners tracked with pyramidal Lucas-Kanade and a
  RANSAC affine fit.
- ``lk-homography``: the same correspondences with a RANSAC homography.
- ``orb-affine`` / ``orb-homography``: ORB features matched by Hamming distance.
- ``none``: always the identity (a static camera).

``make_estimator(..., retry="orb-affine")`` (the default preset's ``cmc_retry``) wraps the estimator in a
:class:`RetryEstimator`: where it fails, the same two frames are matched again with the other one.

Speed comes from a reduced working resolution, and for ``lk-*`` from detecting corners on a
half-size copy of it. The LK estimator detects fresh Shi-Tomasi corners in the previous frame
every frame: re-using the points tracked into it, detecting new ones only when too few
survive (``LKEstimator(refresh_below=...)`` below 1.0), measured less accurate at the same speed.

The estimators live in :mod:`tracker.cmc_lk` and :mod:`tracker.cmc_orb`, their base class and
:class:`CameraMotion` in :mod:`tracker.cmc_base`; this module re-exports them all.
"""

from __future__ import annotations

from tracker.cmc_base import CameraMotion, IdentityEstimator, MotionEstimator, check_frame
from tracker.cmc_lk import LKEstimator
from tracker.cmc_orb import ORBEstimator
from tracker.cmc_retry import RetryEstimator
from tracker.errors import ConfigError

__all__ = [
    "CMC_METHODS",
    "CameraMotion",
    "IdentityEstimator",
    "LKEstimator",
    "MotionEstimator",
    "ORBEstimator",
    "RetryEstimator",
    "check_frame",
    "make_estimator",
]

CMC_METHODS = ("lk-affine", "orb-affine", "lk-homography", "orb-homography", "none")


def make_estimator(method: str, work_width: int = 640, retry: str = "none") -> MotionEstimator:
    """Build the estimator named ``method`` (one of :data:`CMC_METHODS`).

    Args:
        method: "lk-affine", "orb-affine", "lk-homography", "orb-homography" or "none".
        work_width: Working width in pixels (0 keeps the full resolution).
        retry: Another method tried on the same frames where ``method`` fails ("none", or ``method``
            itself: no retry).

    Returns:
        A new estimator with its own state.

    Raises:
        ConfigError: An unknown method.
    """
    if method == "none":  # never fails: nothing to retry
        return IdentityEstimator()
    if retry not in ("none", method):
        return RetryEstimator(make_estimator(method, work_width), make_estimator(retry, work_width))
    parts = method.split("-")
    if method not in CMC_METHODS or len(parts) != 2:
        raise ConfigError(f"unknown camera-motion method {method!r}; choose one of {', '.join(CMC_METHODS)}")
    kind, model = parts
    if kind == "lk":
        return LKEstimator(model, work_width=work_width)
    return ORBEstimator(model, work_width=work_width)
