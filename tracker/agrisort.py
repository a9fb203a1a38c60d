"""AgriSORT: motion-only tracking of static, look-alike objects under a moving camera."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker.association import assign, iou_matrix, visible_fraction
from tracker.base import BackfilledBox, MotionSource, Tracker, Tracks
from tracker.boxes import cxcywh_to_xyxy, xyxy_to_cxcywh
from tracker.cmc import CameraMotion, MotionEstimator, make_estimator
from tracker.config import TrackerConfig
from tracker.errors import InputError
from tracker.inputs import FrameInput, frame_input
from tracker.kalman import BoxKalmanFilter
from tracker.loops import Closure, LoopCloser
from tracker.registration import Registration

__all__ = ["AgriSORT"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
Image = NDArray[np.uint8]

# seconds summed frame by frame carry rounding error: 60 * (1 / 30) > 2.0
_EPS = 1e-6


class AgriSORT(Registration, Tracker):
    """The AgriSORT tracker.

    One Kalman filter per object on [xc, yc, w, h] with no velocity terms; the camera's
    frame-to-frame motion carries every track into the new frame; IoU + Hungarian
    association. IDs, counters and the camera-motion state live on the instance, so
    several trackers may run side by side in one process.

    Args:
        config: The options; ``TrackerConfig.preset("default")`` when omitted.
        estimator: A camera-motion estimator to use instead of the one ``config.cmc`` names.

    Example:
        >>> tracker = AgriSORT(TrackerConfig.preset("paper", fps=30))
        >>> tracks = tracker.update(boxes_xyxy, scores, frame)  # doctest: +SKIP
    """

    def __init__(self, config: TrackerConfig | None = None, estimator: MotionEstimator | None = None) -> None:
        self.config = config if config is not None else TrackerConfig.preset("default")
        self.estimator = (
            estimator
            if estimator is not None
            else make_estimator(self.config.cmc, self.config.cmc_work_width, self.config.cmc_retry)
        )
        self.motion_failures = 0
        self.reregistrations = 0
        cfg = self.config
        self.loops = (
            LoopCloser(
                cfg.keyframe_spacing,
                cfg.loop_min_age_s,
                cfg.loop_check_s,
                cfg.loop_min_inliers,
                cfg.loop_min_overlap,
            )
            if cfg.loop_closure
            else None
        )
        self.reset()

    def reset(self) -> None:
        """Forget every track and the previous frame; IDs start at 1 again."""
        self.estimator.reset()
        self._kf = BoxKalmanFilter(self.config.sigma_q, self.config.sigma_r)
        self._key = np.zeros(0, np.int64)
        self._id = np.zeros(0, np.int64)
        self._hits = np.zeros(0, np.int64)
        self._misses = np.zeros(0, np.int64)
        self._since = np.zeros(0)
        self._score_sum = np.zeros(0)
        self._last_score = np.zeros(0)
        self._history: dict[int, list[tuple[int, FloatArray, float]]] = {}
        self._next_key = 0
        self._next_id = 1
        self._frame_index = 0
        self._last_time: float | None = None
        self._last_good = np.eye(3)
        self._size: tuple[int, int] | None = None
        self.motion_failures = 0
        self.reregistrations = 0
        self._image: tuple[Image, float] | None = None  # this frame's image and its scale (loop closing)
        if self.loops is not None:
            self.loops.reset()

    @property
    def closures(self) -> list[Closure]:
        """The loop closures accepted so far (empty without ``config.loop_closure``), for the alignment."""
        return self.loops.closures if self.loops is not None else []

    def _past(self, seconds: float) -> NDArray[np.bool_]:
        """Tracks unmatched for longer than ``seconds`` (frame-by-frame sums of dt carry rounding error)."""
        return self._since > seconds + _EPS

    @property
    def track_count(self) -> int:
        """IDs given out so far (confirmed tracks)."""
        return self._next_id - 1

    @property
    def frame_count(self) -> int:
        """Frames given to :meth:`update` so far (the next frame's ``Tracks.frame_index``)."""
        return self._frame_index

    def _motion(
        self,
        frame: NDArray[np.uint8] | None,
        motion: FloatArray | None,
        scale: float = 1.0,
        estimated: CameraMotion | None = None,
    ) -> tuple[CameraMotion, MotionSource]:
        """The camera motion of this frame: given, estimated on ``frame`` (or ahead), or a fallback."""
        if motion is not None:
            m = np.asarray(motion, dtype=np.float64)
            if m.shape == (2, 3):
                m = np.vstack([m, [0.0, 0.0, 1.0]])
            if m.shape != (3, 3) or not np.all(np.isfinite(m)):
                raise InputError("motion must be a finite 2x3 or 3x3 matrix")
            if frame is not None:
                self.estimator.reset()  # the estimator's previous frame is stale now
            return CameraMotion(m, True, "given"), "given"
        if frame is None:
            return CameraMotion.identity("no frame"), "none"
        est = estimated if estimated is not None else self.estimator.estimate(frame)
        if est.ok and scale != 1.0:
            # the frame was decoded smaller than the image the boxes refer to
            s = np.diag([scale, scale, 1.0])
            s_inv = np.diag([1.0 / scale, 1.0 / scale, 1.0])
            est = CameraMotion(s_inv @ est.matrix @ s, True, est.reason, est.inliers)
        if est.ok:
            self._last_good = est.matrix
            return est, "estimate"
        if est.reason != "first frame":
            self.motion_failures += 1
        if self.config.cmc_fallback == "last" and est.reason != "first frame":
            return CameraMotion(self._last_good, False, est.reason, 0), "fallback-last"
        return est, "fallback-identity"

    def _dt(self, timestamp: float | None) -> float:
        dt = 1.0 / self.config.fps
        if timestamp is not None:
            if self._last_time is not None and timestamp > self._last_time:
                dt = timestamp - self._last_time
            self._last_time = timestamp
        return dt

    def update(
        self,
        boxes: FloatArray,
        scores: FloatArray,
        frame: NDArray[np.uint8] | None = None,
        *,
        timestamp: float | None = None,
        motion: FloatArray | None = None,
        image_size: tuple[int, int] | None = None,
        estimated: CameraMotion | None = None,
    ) -> Tracks:
        """Advance by one frame.

        Args:
            boxes: (N, 4) detections [x1, y1, x2, y2] in pixels (N may be 0).
            scores: (N,) detection scores.
            frame: The image (BGR or grey uint8) for camera-motion estimation; optional.
            timestamp: The frame's time in seconds; dt comes from consecutive stamps
                (1 / fps without them).
            motion: A known previous->current 3x3 (or 2x3) transform, used instead of estimating.
            image_size: (width, height) of the image the boxes refer to, for clipping and
                visibility. Needed when no frame is given; when the frame is smaller (decoded at
                a reduced size, say), the motion estimated on it is scaled up to these pixels.
            estimated: What this tracker's own ``estimator.estimate(frame)`` returned for this
                frame, called ahead by the caller (on another thread, while the previous frame was
                tracked; every frame in order, none twice): the frame is not estimated again. It
                is used as the estimate would be (scaled, counted, fallen back from).

        Returns:
            The tracks reported in this frame.
        """
        dets, scale, size = frame_input(boxes, scores, frame, image_size, self._size, self.config.min_score)
        self._size = size
        frame_index, dt, cam, source = self._predict(frame, motion, scale, timestamp, estimated)
        match_det, det_free = self._associate(dets)
        track_det = self._apply_matches(match_det, dets, dt)
        track_det = self._spawn(det_free, dets, track_det, dt)
        backfill, track_det = self._confirm_and_prune(frame_index, track_det)
        return self._report(frame_index, track_det, cam, source, backfill)

    def _predict(
        self,
        frame: Image | None,
        motion: FloatArray | None,
        scale: float,
        timestamp: float | None,
        estimated: CameraMotion | None = None,
    ) -> tuple[int, float, CameraMotion, MotionSource]:
        """Find the time step and the camera motion, and carry every track into this frame.

        Returns:
            This frame's index, the time step in seconds, the camera motion and its source.
        """
        dt = self._dt(timestamp)
        cam, source = self._motion(frame, motion, scale, estimated)
        frame_index = self._frame_index
        self._frame_index += 1
        self._kf.predict(cam.matrix, dt, self.config.predict_size)
        if self.loops is not None and self._size is not None:
            self._image = None if frame is None else (frame, scale)
            self.loops.advance(cam.matrix, dt, self._size)
            self._close_loop(force=False)
        return frame_index, dt, cam, source

    def _associate(self, detections: FrameInput) -> tuple[IntArray, BoolArray]:
        """Match the predicted tracks to the detections, pass by pass.

        The first pass matches the active tracks to the (high-score) detections; then, as the
        configuration asks, the camera motion is refined with the matched tracks' residual,
        the low-score pass matches what is left to low-score detections, and the world-memory
        pass re-finds remembered tracks.

        Returns:
            For each track, the index into ``detections`` of its detection (-1: none), and for
            each detection whether it is still free.
        """
        cfg = self.config
        d_boxes, d_scores = detections.boxes, detections.scores
        t_boxes = cxcywh_to_xyxy(self._kf.x)
        visible = visible_fraction(t_boxes, self._size)
        confirmed = self._id > 0
        active = (~confirmed) | (~self._past(cfg.max_coast_s) & (visible >= cfg.min_visible))
        match_det = np.full(len(self._kf), -1, np.intp)
        det_free = np.ones(len(d_scores), bool)
        high = d_scores >= cfg.high_score if cfg.low_score_pass else np.ones(len(d_scores), bool)

        def run_pass(tracks: IntArray, dets: IntArray, gate: float) -> IntArray:
            if len(tracks) == 0 or len(dets) == 0:
                return np.zeros(0, np.intp)
            res = assign(iou_matrix(t_boxes[tracks], d_boxes[dets]), gate)
            match_det[tracks[res.rows]] = dets[res.cols]
            det_free[dets[res.cols]] = False
            return tracks[res.rows]

        first = run_pass(active.nonzero()[0], high.nonzero()[0], cfg.iou_threshold)
        if cfg.refine_motion:
            self._refine_motion(first, match_det, t_boxes, d_boxes)
        if cfg.low_score_pass:
            run_pass(
                (active & confirmed & (match_det < 0)).nonzero()[0],
                (det_free & ~high).nonzero()[0],
                cfg.low_iou_threshold,
            )
        if cfg.world_memory:
            if cfg.reregister:
                remembered = confirmed & (match_det < 0) & self._past(cfg.max_coast_s)
                self._reregister(remembered, visible >= cfg.min_visible, t_boxes, d_boxes[det_free & high])
            run_pass(
                (confirmed & (match_det < 0)).nonzero()[0], (det_free & high).nonzero()[0], cfg.memory_iou
            )
        return match_det, det_free

    def _apply_matches(self, match_det: IntArray, dets: FrameInput, dt: float) -> NDArray[np.int64]:
        """Correct the matched tracks with their detections and count hits and misses.

        Returns:
            For each track, the input index of its detection in this frame (-1: none).
        """
        kf, det_idx, d_boxes, d_scores = self._kf, dets.index, dets.boxes, dets.scores
        matched = (match_det >= 0).nonzero()[0]
        kf.update(matched, xyxy_to_cxcywh(d_boxes[match_det[matched]]), dt)
        m_scores = d_scores[match_det[matched]]
        self._hits[matched] += 1
        self._score_sum[matched] += m_scores
        self._last_score[matched] = m_scores
        unmatched = match_det < 0
        self._misses[unmatched] += 1
        self._since[unmatched] += dt
        self._misses[matched] = 0
        self._since[matched] = 0.0
        return np.where(match_det >= 0, det_idx[np.maximum(match_det, 0)] if len(det_idx) else -1, -1)

    def _spawn(
        self, det_free: BoolArray, dets: FrameInput, track_det: NDArray[np.int64], dt: float
    ) -> NDArray[np.int64]:
        """Start a tentative track at every detection left unmatched.

        Returns:
            ``track_det`` extended with the input index of each new track's detection.
        """
        det_idx, d_boxes, d_scores = dets.index, dets.boxes, dets.scores
        new = det_free.nonzero()[0]
        if len(new):
            self._kf.add(xyxy_to_cxcywh(d_boxes[new]), dt)
            keys = np.arange(self._next_key, self._next_key + len(new), dtype=np.int64)
            self._next_key += len(new)
            self._key = np.concatenate([self._key, keys])
            self._id = np.concatenate([self._id, np.zeros(len(new), np.int64)])
            self._hits = np.concatenate([self._hits, np.ones(len(new), np.int64)])
            self._misses = np.concatenate([self._misses, np.zeros(len(new), np.int64)])
            self._since = np.concatenate([self._since, np.zeros(len(new))])
            self._score_sum = np.concatenate([self._score_sum, d_scores[new]])
            self._last_score = np.concatenate([self._last_score, d_scores[new]])
            track_det = np.concatenate([track_det, det_idx[new]])
        return track_det

    def _confirm_and_prune(
        self, frame_index: int, track_det: NDArray[np.int64]
    ) -> tuple[list[BackfilledBox], NDArray[np.int64]]:
        """Confirm tracks that earned it, then drop the expired ones; returns their backfill."""
        cfg = self.config
        x = self._kf.x
        tentative = self._id == 0
        mean_score = self._score_sum / np.maximum(self._hits, 1)
        earned = (self._hits >= cfg.min_hits) & (mean_score >= cfg.confirm_score)
        earned |= self._last_score >= cfg.instant_score
        promote = (tentative & earned & (self._misses == 0)).nonzero()[0]
        out: list[BackfilledBox] = []
        for i in promote:
            self._id[i] = self._next_id
            self._next_id += 1
            for f, box, score in self._history.pop(int(self._key[i]), []):
                out.append(BackfilledBox(f, int(self._id[i]), box, score))
        if cfg.backfill:
            still = ((self._id == 0) & (track_det >= 0)).nonzero()[0]
            boxes = self._clip(cxcywh_to_xyxy(x[still]))
            for j, i in enumerate(still):
                self._history.setdefault(int(self._key[i]), []).append(
                    (frame_index, boxes[j], float(self._last_score[i]))
                )
        # drop tentative tracks that missed too often, and confirmed ones past their time
        drop = (self._id == 0) & (self._misses > cfg.tentative_max_misses)
        if cfg.world_memory:
            drop |= (self._id > 0) & self._past(cfg.memory_s)
        else:
            vis = visible_fraction(cxcywh_to_xyxy(x), self._size)
            drop |= (self._id > 0) & (self._past(cfg.max_coast_s) | (vis < cfg.min_visible))
        if drop.any():
            for key in self._key[drop & (self._id == 0)]:
                self._history.pop(int(key), None)
            keep = ~drop
            self._kf.keep(keep)
            for name in ("_key", "_id", "_hits", "_misses", "_since", "_score_sum", "_last_score"):
                setattr(self, name, getattr(self, name)[keep])
            track_det = track_det[keep]
        return out, track_det

    def finish(self) -> list[BackfilledBox]:
        """End the recording (offline runs): confirm the tentative tracks that it cut short.

        With ``config.end_confirm``, a tentative track first detected in the last ``min_hits - 1`` frames
        (the recording ended before it could have ``min_hits`` detections) is confirmed where its mean
        score is at least ``config.end_score``. Call it once, after the last :meth:`update`.

        Returns:
            The boxes of the tracks confirmed now, with their new ids, as ``Tracks.backfill`` holds those
            of tracks confirmed during the run (empty without ``end_confirm`` or ``backfill``).
        """
        cfg = self.config
        out: list[BackfilledBox] = []
        if not cfg.end_confirm:
            return out
        mean_score = self._score_sum / np.maximum(self._hits, 1)
        for i in ((self._id == 0) & (mean_score >= cfg.end_score)).nonzero()[0]:
            history = self._history.get(int(self._key[i]))
            if history and self._frame_index - history[0][0] < cfg.min_hits:
                self._id[i] = self._next_id
                self._next_id += 1
                out.extend(BackfilledBox(f, int(self._id[i]), box, s) for f, box, s in history)
                del self._history[int(self._key[i])]
        return out

    def _clip(self, boxes: FloatArray) -> FloatArray:
        if self._size is None:
            return boxes
        w, h = self._size
        return np.minimum(np.maximum(boxes, 0.0), (w, h, w, h))  # np.clip's values, to the bit, faster

    def _report(
        self,
        frame_index: int,
        track_det: NDArray[np.int64],
        cam: CameraMotion,
        source: MotionSource,
        backfill: list[BackfilledBox],
    ) -> Tracks:
        cfg = self.config
        boxes = cxcywh_to_xyxy(self._kf.x)
        vis = visible_fraction(boxes, self._size)
        matched = track_det >= 0
        show = (self._id > 0) & (vis >= cfg.min_visible) & (matched | ~self._past(cfg.max_coast_s))
        idx = show.nonzero()[0]
        order = idx[np.argsort(self._id[idx], kind="stable")]
        return Tracks(
            frame_index=frame_index,
            ids=self._id[order].copy(),
            boxes=self._clip(boxes[order]),
            scores=self._last_score[order].copy(),
            coasting=~matched[order],
            det_index=track_det[order].astype(np.int64),
            motion=cam,
            motion_source=source,
            backfill=backfill,
        )
