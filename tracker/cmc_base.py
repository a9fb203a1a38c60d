"""The camera-motion types and the estimator base class (the estimators: :mod:`tracker.cmc`)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from tracker.errors import ConfigError, InputError

__all__ = [
    "FIRST_FRAME",
    "OVEREXPOSED",
    "CameraMotion",
    "IdentityEstimator",
    "MotionEstimator",
    "check_frame",
    "too_small",
]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

FIRST_FRAME = "first frame"  # the reason of the estimate with no previous frame
OVEREXPOSED = "over-exposed frame"  # the reason of the estimate on a frame too bright to match


def too_small(gray: Image, side: int) -> CameraMotion | None:
    """A failed estimate where ``gray`` is under ``side`` pixels on a side (no feature fits), else None."""
    h, w = gray.shape[:2]
    if min(h, w) < side:
        return CameraMotion.identity(f"frame too small for features ({w}x{h})")
    return None


def check_frame(frame: object) -> None:
    """Raise :class:`InputError` unless ``frame`` is a grey, BGR or BGRA uint8 image."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim not in (2, 3):
        raise InputError("frame must be a uint8 array of shape (H, W), (H, W, 3) or (H, W, 4)")
    if frame.ndim == 3 and frame.shape[2] not in (3, 4):
        raise InputError(f"frame must have 3 (BGR) or 4 (BGRA) channels, got {frame.shape[2]}")


@dataclass(frozen=True)
class CameraMotion:
    """One frame-to-frame camera-motion estimate.

    Attributes:
        matrix: 3x3 transform from previous-frame pixels to current-frame pixels.
        ok: Whether the estimator produced it (False: ``matrix`` is the identity).
        reason: "ok", or why the estimate failed.
        inliers: Correspondences that agreed with the transform.
    """

    matrix: FloatArray
    ok: bool
    reason: str = "ok"
    inliers: int = 0

    @staticmethod
    def identity(reason: str) -> CameraMotion:
        """A failed estimate: the identity, with the reason."""
        return CameraMotion(np.eye(3), False, reason, 0)


_PREPARED_KEPT = 4
"""Frames whose grey working image an estimator keeps for :meth:`MotionEstimator.prepared`."""


class MotionEstimator(ABC):
    """Base class: feed frames in order with :meth:`estimate`; :meth:`reset` starts over.

    Args:
        model: "affine" or "homography".
        work_width: Width in pixels the frame is resized to before estimation (0: full size).
        min_inliers: Fewest RANSAC inliers an estimate needs.
        ransac_px: RANSAC reprojection threshold, in working-resolution pixels.
        overexposed: Mean grey level above which a frame counts as over-exposed.
    """

    def __init__(
        self,
        model: str = "affine",
        work_width: int = 640,
        min_inliers: int = 12,
        ransac_px: float = 1.0,
        overexposed: float = 235.0,
    ) -> None:
        if model not in ("affine", "homography"):
            raise ConfigError(f"camera-motion model must be 'affine' or 'homography', got {model!r}")
        if work_width < 0 or min_inliers < 3 or ransac_px <= 0:
            raise ConfigError("work_width must be >= 0, min_inliers >= 3 and ransac_px > 0")
        self.model = model
        self.work_width = int(work_width)
        self.min_inliers = int(min_inliers)
        self.ransac_px = float(ransac_px)
        self.overexposed = float(overexposed)
        self._scale = 1.0
        # the last few frames estimate() saw and their grey images (a caller that estimates ahead on
        # another thread asks for a frame or two back)
        self._prepared: deque[tuple[Image, Image]] = deque(maxlen=_PREPARED_KEPT)

    def reset(self) -> None:
        """Forget the previous frame."""
        self._prepared.clear()
        self._reset_state()

    @abstractmethod
    def _reset_state(self) -> None: ...

    @abstractmethod
    def _estimate_gray(self, gray: Image) -> CameraMotion: ...

    def prepare(self, frame: Image) -> Image:
        """Convert a frame to the grey working image.

        Args:
            frame: (H, W, 3) BGR, (H, W, 4) BGRA or (H, W) grey uint8 image.

        Returns:
            The grey image at the working resolution.
        """
        gray, self._scale = self._gray(frame)
        return gray

    def _gray(self, frame: Image) -> tuple[Image, float]:
        """The grey working image and its scale (working pixels per frame pixel); changes no state."""
        check_frame(frame)
        w = frame.shape[1]
        small = frame
        scale = 1.0
        if self.work_width and w > self.work_width:
            # shrinking first and converting the small image is cheaper than the other way round
            scale = self.work_width / w
            h = max(1, round(frame.shape[0] * scale))
            small = np.asarray(
                cv2.resize(frame, (self.work_width, h), interpolation=cv2.INTER_AREA), np.uint8
            )
        if small.ndim == 3:
            code = cv2.COLOR_BGR2GRAY if small.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            small = np.asarray(cv2.cvtColor(small, code), np.uint8)
        return np.ascontiguousarray(small), scale

    def estimate(self, frame: Image) -> CameraMotion:
        """Estimate the motion from the previous frame to ``frame``.

        The first frame after construction or :meth:`reset` returns a failed estimate
        with reason ``FIRST_FRAME`` ("first frame").
        """
        gray = self.prepare(frame)
        self._prepared.append((frame, gray))
        return self._to_full(self._estimate_gray(gray))

    def prepared(self, frame: Image) -> Image:
        """The grey working image of ``frame``: one :meth:`estimate` made lately, if of this very array.

        Loop closing needs the frame's grey image too; on a frame just estimated (or one of the few
        before it, where the motion is estimated ahead) it is not made twice. Changes no state.
        """
        for seen, gray in reversed(list(self._prepared)):  # a copy: another thread may append
            if seen is frame:
                return gray
        return self._gray(frame)[0]

    def _to_full(self, motion: CameraMotion) -> CameraMotion:
        if not motion.ok or self._scale == 1.0:
            return motion
        s = np.diag([self._scale, self._scale, 1.0])
        s_inv = np.diag([1.0 / self._scale, 1.0 / self._scale, 1.0])
        return CameraMotion(s_inv @ motion.matrix @ s, True, motion.reason, motion.inliers)

    def _fit(
        self, src: NDArray[np.float32], dst: NDArray[np.float32]
    ) -> tuple[CameraMotion, NDArray[np.bool_]]:
        """Robustly fit the model to correspondences; returns the motion and the inlier mask."""
        none = np.zeros(len(src), dtype=bool)
        if len(src) < self.min_inliers:
            return CameraMotion.identity(f"too few correspondences ({len(src)})"), none
        if self.model == "affine":
            m, inl = cv2.estimateAffine2D(
                src,
                dst,
                method=cv2.RANSAC,
                ransacReprojThreshold=self.ransac_px,
                maxIters=500,
                confidence=0.995,
                refineIters=10,
            )
            matrix: FloatArray | None = None if m is None else np.vstack([m, [0.0, 0.0, 1.0]])
        else:
            m, inl = cv2.findHomography(src, dst, cv2.RANSAC, self.ransac_px, maxIters=500, confidence=0.995)
            matrix = None if m is None or abs(m[2, 2]) < 1e-12 else m / m[2, 2]
        if matrix is None or inl is None or not np.all(np.isfinite(matrix)):
            return CameraMotion.identity("no transform found"), none
        mask = inl.ravel().astype(bool)
        n_in = int(mask.sum())
        if n_in < self.min_inliers:
            return CameraMotion.identity(f"too few inliers ({n_in})"), mask
        return CameraMotion(matrix.astype(np.float64), True, "ok", n_in), mask


class IdentityEstimator(MotionEstimator):
    """A static camera: every estimate is the identity and counts as a success."""

    def _reset_state(self) -> None:
        return None

    def estimate(self, frame: Image) -> CameraMotion:
        """Return the identity."""
        return CameraMotion(np.eye(3), True, "ok", 0)

    def _estimate_gray(self, gray: Image) -> CameraMotion:
        return CameraMotion(np.eye(3), True, "ok", 0)
