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

Speed comes from a reduced working resolution and from re-using the corners tracked into
the previous frame, detecting new ones only when too few survive.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from tracker.errors import ConfigError, InputError

__all__ = [
    "CMC_METHODS",
    "CameraMotion",
    "IdentityEstimator",
    "LKEstimator",
    "MotionEstimator",
    "ORBEstimator",
    "check_frame",
    "make_estimator",
]

CMC_METHODS = ("lk-affine", "orb-affine", "lk-homography", "orb-homography", "none")

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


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

    def reset(self) -> None:
        """Forget the previous frame."""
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
        check_frame(frame)
        w = frame.shape[1]
        small = frame
        if self.work_width and w > self.work_width:
            # shrinking first and converting the small image is cheaper than the other way round
            self._scale = self.work_width / w
            h = max(1, round(frame.shape[0] * self._scale))
            small = np.asarray(
                cv2.resize(frame, (self.work_width, h), interpolation=cv2.INTER_AREA), np.uint8
            )
        else:
            self._scale = 1.0
        if small.ndim == 3:
            code = cv2.COLOR_BGR2GRAY if small.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            small = np.asarray(cv2.cvtColor(small, code), np.uint8)
        return np.ascontiguousarray(small)

    def estimate(self, frame: Image) -> CameraMotion:
        """Estimate the motion from the previous frame to ``frame``.

        The first frame after construction or :meth:`reset` returns a failed estimate
        with reason "first frame".
        """
        gray = self.prepare(frame)
        return self._to_full(self._estimate_gray(gray))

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
            return CameraMotion.identity("first frame")
        if cv2.mean(gray)[0] > self.overexposed:
            self._pts = None
            self._guess = None
            return CameraMotion.identity("over-exposed frame")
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
        # re-use the inliers, now at their positions in this frame, as next frame's corners
        self._pts = dst[inliers].reshape(-1, 1, 2) if motion.ok else None
        return motion


class ORBEstimator(MotionEstimator):
    """ORB features matched between consecutive frames by Hamming distance.

    Args:
        model: "affine" or "homography".
        n_features: ORB features per frame.
        ratio: Lowe's ratio test threshold.
        **kwargs: Passed to :class:`MotionEstimator`.
    """

    def __init__(
        self, model: str = "affine", n_features: int = 1000, ratio: float = 0.8, **kwargs: float
    ) -> None:
        kwargs.setdefault("ransac_px", 2.0)
        super().__init__(model, **kwargs)  # type: ignore[arg-type]
        self.n_features = int(n_features)
        self.ratio = float(ratio)
        self._orb = cv2.ORB.create(nfeatures=self.n_features, fastThreshold=10)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self._prev: tuple[NDArray[np.float32], NDArray[np.uint8]] | None = None

    def _reset_state(self) -> None:
        self._prev = None

    def _estimate_gray(self, gray: Image) -> CameraMotion:
        kps, desc = self._orb.detectAndCompute(gray, None)
        prev = self._prev
        if desc is None or len(kps) == 0:
            self._prev = None
            return CameraMotion.identity("too few corners (0)")
        pts = np.array([k.pt for k in kps], np.float32)
        self._prev = (pts, np.asarray(desc, np.uint8))
        if prev is None:
            return CameraMotion.identity("first frame")
        if cv2.mean(gray)[0] > self.overexposed:
            return CameraMotion.identity("over-exposed frame")
        prev_pts, prev_desc = prev
        if len(prev_desc) < 2 or len(desc) < 2:
            return CameraMotion.identity(f"too few corners ({min(len(prev_desc), len(desc))})")
        pairs = self._matcher.knnMatch(prev_desc, desc, k=2)
        src_i, dst_i = [], []
        for pair in pairs:
            if len(pair) == 2 and pair[0].distance < self.ratio * pair[1].distance:
                src_i.append(pair[0].queryIdx)
                dst_i.append(pair[0].trainIdx)
        src = prev_pts[np.array(src_i, dtype=np.intp)]
        dst = pts[np.array(dst_i, dtype=np.intp)]
        motion, _ = self._fit(src.reshape(-1, 2), dst.reshape(-1, 2))
        return motion


def make_estimator(method: str, work_width: int = 640) -> MotionEstimator:
    """Build the estimator named ``method`` (one of :data:`CMC_METHODS`).

    Args:
        method: "lk-affine", "orb-affine", "lk-homography", "orb-homography" or "none".
        work_width: Working width in pixels (0 keeps the full resolution).

    Returns:
        A new estimator with its own state.
    """
    if method == "none":
        return IdentityEstimator()
    parts = method.split("-")
    if method not in CMC_METHODS or len(parts) != 2:
        raise ConfigError(f"unknown camera-motion method {method!r}; choose one of {', '.join(CMC_METHODS)}")
    kind, model = parts
    if kind == "lk":
        return LKEstimator(model, work_width=work_width)
    return ORBEstimator(model, work_width=work_width)
