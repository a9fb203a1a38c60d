"""Camera motion from ORB features matched between consecutive frames."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from tracker.cmc_base import FIRST_FRAME, OVEREXPOSED, CameraMotion, MotionEstimator, too_small

__all__ = ["ORBEstimator"]

Image = NDArray[np.uint8]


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
        # ORB finds no keypoint within its edge threshold of the border, and its pyramid cannot shrink
        # an image one pixel high or wide (cv2.error): on a smaller frame there is nothing to match
        small = too_small(gray, 2 * self._orb.getEdgeThreshold() + 1)
        if small is not None:
            self._prev = None
            return small
        kps, desc = self._orb.detectAndCompute(gray, None)
        prev = self._prev
        if desc is None or len(kps) == 0:
            self._prev = None
            return CameraMotion.identity("too few corners (0)")
        pts = np.array([k.pt for k in kps], np.float32)
        self._prev = (pts, np.asarray(desc, np.uint8))
        if prev is None:
            return CameraMotion.identity(FIRST_FRAME)
        if cv2.mean(gray)[0] > self.overexposed:
            return CameraMotion.identity(OVEREXPOSED)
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
