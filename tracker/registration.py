"""The tracker's registrations: loop closures verified by the image, re-registration proposals, refinement.

:class:`Registration` holds the methods by which :class:`tracker.AgriSORT` moves its tracks beyond the
frame-to-frame camera motion; the tracker's state (its Kalman filter, ids and clocks) lives on the
tracker instance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker.boxes import cxcywh_to_xyxy, xyxy_to_cxcywh
from tracker.cmc import MotionEstimator
from tracker.config import TrackerConfig
from tracker.kalman import BoxKalmanFilter
from tracker.loops import LoopCloser, corrected_centres
from tracker.reregister import map_offset

__all__ = ["Registration"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
Image = NDArray[np.uint8]


class Registration:
    """The registration steps of :class:`tracker.AgriSORT` (a base class; it keeps no state of its own)."""

    config: TrackerConfig
    estimator: MotionEstimator
    loops: LoopCloser | None
    reregistrations: int
    _kf: BoxKalmanFilter
    _id: NDArray[np.int64]
    _misses: NDArray[np.int64]
    _since: FloatArray
    _image: tuple[Image, float] | None

    def _close_loop(self, force: bool) -> bool:
        """Register this frame against an old keyframe where due; an accepted closure corrects the tracks.

        Returns:
            Whether a closure was accepted (every track's centre corrected by its share of the drift).
        """
        if self.loops is None or self._image is None:
            return False
        frame, scale = self._image

        def prepare() -> tuple[Image, float]:
            gray = self.estimator.prepared(frame)
            return gray, frame.shape[1] / gray.shape[1] / scale

        correction = self.loops.check(prepare, force)
        if correction is None:
            return False
        self._kf.x[:, :2] = corrected_centres(self._kf.x[:, :2], self._since, correction)
        return True

    def _reregister(
        self, remembered: BoolArray, in_view: BoolArray, t_boxes: FloatArray, free: FloatArray
    ) -> None:
        """Shift the remembered tracks by the drift that several of them in view agree on.

        A loop closure on the remembered bunches (:func:`tracker.reregister.map_offset`); ``t_boxes`` is
        updated in place.
        """
        seen = (remembered & in_view).nonzero()[0]
        offset = map_offset(self._kf.x[seen], xyxy_to_cxcywh(free), self.config.reregister_support)
        if offset is not None and self.loops is not None:  # a proposal: only the image may confirm it
            if self._close_loop(force=True):
                t_boxes[:] = cxcywh_to_xyxy(self._kf.x)
                self.reregistrations += 1
        elif offset is not None:
            rows = remembered.nonzero()[0]
            self._kf.shift(rows, offset)
            t_boxes[rows] = cxcywh_to_xyxy(self._kf.x[rows])
            self.reregistrations += 1

    def _refine_motion(
        self, first: IntArray, match_det: IntArray, t_boxes: FloatArray, d_boxes: FloatArray
    ) -> None:
        """Shift the unmatched tracks by the median residual of the reliable first-pass matches.

        Reliable: confirmed and matched in the previous frame too; at least 3 are needed. The
        shifted tracks' rows of ``t_boxes`` are updated in place.
        """
        kf, confirmed = self._kf, self._id > 0
        reliable = first[confirmed[first] & (self._misses[first] == 0)]
        if len(reliable) >= 3:
            residual = np.median(
                xyxy_to_cxcywh(d_boxes[match_det[reliable]])[:, :2] - kf.x[reliable, :2], axis=0
            )
            rest = (match_det < 0).nonzero()[0]
            kf.shift(rest, residual)
            t_boxes[rest] = cxcywh_to_xyxy(kf.x[rest])
