"""A camera-motion estimator with a second one tried on the same two frames where the first fails."""

from __future__ import annotations

from tracker.cmc_base import FIRST_FRAME, OVEREXPOSED, CameraMotion, Image, MotionEstimator
from tracker.errors import ConfigError

__all__ = ["RetryEstimator"]


class RetryEstimator(MotionEstimator):
    """Estimate with ``primary``; where it fails, estimate the same frame pair again with ``secondary``.

    Lucas-Kanade flow fails on a jerk of the camera (the corners move farther than its pyramid
    reaches: "too few inliers"); ORB matching does not depend on how far they moved, so it recovers
    those frames, at its own cost only on them. A first frame and an over-exposed one are not retried:
    there is nothing to match. Both estimators work on the same grey image at the same working width.

    Args:
        primary: The estimator used on every frame.
        secondary: The estimator tried where ``primary`` fails.

    Raises:
        ConfigError: The two have different working widths.

    Attributes:
        retries: Frames on which ``secondary`` was tried.
        recovered: Frames on which it succeeded.
    """

    def __init__(self, primary: MotionEstimator, secondary: MotionEstimator) -> None:
        if primary.work_width != secondary.work_width:
            raise ConfigError("both estimators must work at the same width")
        super().__init__(
            primary.model, primary.work_width, primary.min_inliers, primary.ransac_px, primary.overexposed
        )
        self.primary = primary
        self.secondary = secondary
        self._prev: Image | None = None
        self.retries = 0
        self.recovered = 0

    def _reset_state(self) -> None:
        self.primary.reset()
        self.secondary.reset()
        self._prev = None

    def _estimate_gray(self, gray: Image) -> CameraMotion:
        prev, self._prev = self._prev, gray
        motion = self.primary._estimate_gray(gray)
        if motion.ok or prev is None or motion.reason in (FIRST_FRAME, OVEREXPOSED):
            return motion
        self.retries += 1
        self.secondary._estimate_gray(prev)  # the secondary is always fresh here (reset below)
        second = self.secondary._estimate_gray(gray)
        self.secondary.reset()  # it holds this frame's features; it starts afresh on its next retry
        if not second.ok:
            return motion
        self.recovered += 1
        return second
