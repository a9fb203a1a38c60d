"""Camera motion from Shi-Tomasi corners tracked with pyramidal Lucas-Kanade optical flow."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from tracker.cmc_base import FIRST_FRAME, OVEREXPOSED, CameraMotion, MotionEstimator, too_small
from tracker.errors import ConfigError

__all__ = ["LKEstimator"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


class LKEstimator(MotionEstimator):
    """Shi-Tomasi corners tracked with pyramidal Lucas-Kanade optical flow.

    Args:
        model: "affine" or "homography".
        max_corners: Corners tracked per frame.
        refresh_below: Fraction of ``max_corners``; when fewer of the points tracked into the
            previous frame survive, corners are detected anew. 1.0 (the default) detects fresh
            corners every frame, which the benchmark found more accurate than re-using tracked
            points at the same speed, since detection runs at ``detect_scale``.
        quality: Shi-Tomasi quality level.
        min_distance: Smallest distance between corners, in working pixels.
        win_size: Lucas-Kanade window side, in working pixels.
        levels: Pyramid levels above the base image.
        detect_scale: Corners are detected on the working image scaled by this factor.
        grid: Columns and rows of cells over which corners are spread evenly (None: strongest first).
        iterations: Most Lucas-Kanade iterations per pyramid level.
        **kwargs: Passed to :class:`MotionEstimator`.
    """

    def __init__(
        self,
        model: str = "affine",
        max_corners: int = 150,
        refresh_below: float = 1.0,
        quality: float = 0.01,
        min_distance: float = 10.0,
        win_size: int = 15,
        levels: int = 2,
        detect_scale: float = 0.5,
        grid: tuple[int, int] | None = (8, 5),
        iterations: int = 10,
        **kwargs: float,
    ) -> None:
        super().__init__(model, **kwargs)  # type: ignore[arg-type]
        if max_corners < 3 or not 0.0 < detect_scale <= 1.0 or win_size < 3 or levels < 0:
            raise ConfigError(
                "max_corners >= 3, 0 < detect_scale <= 1, win_size >= 3 and levels >= 0 are needed"
            )
        self.detect_scale = float(detect_scale)
        self.grid = grid
        # detect more corners than needed so that every cell of the grid can get its share
        self.gftt_factor = 3 if grid else 1
        self.max_corners = int(max_corners)
        self.refresh_below = float(refresh_below)
        self.quality = float(quality)
        self.min_distance = float(min_distance)
        self.win_size = int(win_size)
        self.levels = int(levels)
        self.iterations = int(iterations)
        self._criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, self.iterations, 0.03)
        self._prev: Image | None = None
        self._pts: NDArray[np.float32] | None = None
        self._guess: FloatArray | None = None

    def _reset_state(self) -> None:
        self._prev = None
        self._pts = None
        self._guess = None

    def _flow(
        self, prev: Image, gray: Image, pts: NDArray[np.float32], guess: FloatArray | None
    ) -> tuple[CameraMotion, NDArray[np.float32], NDArray[np.bool_]]:
        """Track ``pts`` from ``prev`` into ``gray`` (starting from where ``guess`` puts them) and fit."""
        win = (self.win_size, self.win_size)
        if guess is None:
            nxt, status, _err = cv2.calcOpticalFlowPyrLK(
                prev,
                gray,
                pts,
                None,
                winSize=win,
                maxLevel=self.levels,
                criteria=self._criteria,
            )
        else:
            start = (
                cv2.transform(pts, guess[:2])
                if guess[2, 0] == 0 and guess[2, 1] == 0
                else cv2.perspectiveTransform(pts, guess)
            )
            nxt, status, _err = cv2.calcOpticalFlowPyrLK(
                prev,
                gray,
                pts,
                start.astype(np.float32),
                winSize=win,
                maxLevel=self.levels,
                criteria=self._criteria,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            )
        good = status.ravel() == 1
        src, dst = pts[good].reshape(-1, 2), nxt[good].reshape(-1, 2)
        motion, inliers = self._fit(src, dst)
        return motion, dst, inliers

    def _corners(self, gray: Image) -> NDArray[np.float32]:
        f = self.detect_scale
        small = gray
        if f < 1.0:
            size = (max(1, round(gray.shape[1] * f)), max(1, round(gray.shape[0] * f)))
            small = np.asarray(cv2.resize(gray, size, interpolation=cv2.INTER_AREA), np.uint8)
        pts = cv2.goodFeaturesToTrack(
            small,
            maxCorners=self.max_corners * self.gftt_factor,
            qualityLevel=self.quality,
            minDistance=max(1.0, self.min_distance * f),
            blockSize=3,
        )
        if pts is None:
            return np.zeros((0, 1, 2), np.float32)
        pts = pts.reshape(-1, 2)
        if self.grid:
            gx, gy = self.grid
            h, w = small.shape[:2]
            cell = (pts[:, 0] * gx / w).astype(int).clip(0, gx - 1) + gx * (pts[:, 1] * gy / h).astype(
                int
            ).clip(0, gy - 1)
            # gftt sorts by corner strength: keep the strongest few in each cell
            order = np.argsort(cell, kind="stable")
            c = cell[order]
            first = np.searchsorted(c, c, side="left")
            rank = np.arange(len(c)) - first
            per = max(1, self.max_corners // (gx * gy))
            pts = pts[order[rank < per]]
        pts = pts.reshape(-1, 1, 2)
        return (pts / f).astype(np.float32) if f < 1.0 else pts.astype(np.float32)

    def _estimate_gray(self, gray: Image) -> CameraMotion:
        prev, self._prev = self._prev, gray
        if prev is None or prev.shape != gray.shape:
            self._pts = None
            self._guess = None
            return CameraMotion.identity(FIRST_FRAME)
        if cv2.mean(gray)[0] > self.overexposed:
            self._pts = None
            self._guess = None
            return CameraMotion.identity(OVEREXPOSED)
        small = too_small(gray, 3)  # the corner detector's 3x3 block
        if small is not None:
            self._pts = None
            self._guess = None
            return small
        pts = self._pts
        if pts is None or self.refresh_below >= 1.0 or len(pts) < self.refresh_below * self.max_corners:
            pts = self._corners(prev)
        if len(pts) < self.min_inliers:
            self._pts = None
            return CameraMotion.identity(f"too few corners ({len(pts)})")
        motion, dst, inliers = self._flow(prev, gray, pts, self._guess)
        if not motion.ok and self._guess is not None:
            # the camera changed course: try again from no motion
            motion, dst, inliers = self._flow(prev, gray, pts, None)
        self._guess = motion.matrix if motion.ok else None
        # the inliers, now at their positions in this frame, are next frame's corners when
        # refresh_below < 1 (the default 1.0 detects fresh ones every frame)
        self._pts = dst[inliers].reshape(-1, 1, 2) if motion.ok else None
        return motion
