"""Loop closures verified by the image: keyframes along the walk, and the frame registered against them.

Chained frame-to-frame camera motion drifts. When the camera comes back to a part of the row it saw more
than a few seconds ago, the remembered bunches are where the drifted chain puts them, and on a row of
look-alike bunches a drift of one bunch spacing re-finds the neighbour. A visual SLAM system closes such
a loop with the image, never with the map's objects alone: :class:`LoopCloser` keeps sparse keyframes
(ORB features, the frame's transform to the row frame and a JPEG thumbnail of its image) and, where the
predicted view overlaps an old keyframe, registers the frame against it (features matched, a RANSAC
similarity, then refined on the two images by :func:`tracker.closerefine.refine_closure`). A closure is
accepted only with enough inliers, a sane transform, images that line up, and a correction that agrees
with the predicted overlap.

An accepted closure gives two things: the correction of the current frame's pose (the tracker carries its
remembered tracks by it, weighted by how long ago each was last seen, as a pose graph would spread the
error), and a :class:`Closure` edge for the offline global alignment (:mod:`tracker.posegraph`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from tracker.closerefine import decode_thumbnail, encode_thumbnail, refine_closure
from tracker.closures import (
    SCREEN_ABOVE,
    SCREEN_SLACK_PX,
    UNIT_GRID,
    Closure,
    Correction,
    LoopStats,
    corrected_centres,
    view_overlap,
    view_overlaps,
)
from tracker.closures import apply_transform as _apply
from tracker.errors import ConfigError
from tracker.growing import with_room
from tracker.keyframes import KeyframeData, KeyframeStore, MemoryKeyframes

__all__ = [
    "Closure",
    "Correction",
    "LoopCloser",
    "LoopStats",
    "corrected_centres",
]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


@dataclass
class _Keyframe:
    frame: int
    time: float
    pose: FloatArray  # 3x3: this keyframe's pixels -> row frame
    centre: FloatArray  # (2,) its image centre in the row frame
    handle: int  # its features and thumbnail in the store
    thumb_scale: float  # the thumbnail's pixels -> full-resolution ones


class LoopCloser:
    """Keyframes and image-verified loop closures for one walk.

    Feed every frame's camera motion with :meth:`advance`, then call :meth:`check` on the frames where
    the image is at hand. Keyframes are kept where the view has moved by ``spacing`` of its width from
    every kept one, so their number grows with the ground covered, not with time (and is capped at
    ``max_keyframes``, the oldest dropped first).

    Args:
        spacing: A new keyframe where the view's centre is this fraction of its width from every keyframe.
        min_age_s: A keyframe younger than this is not a loop (the frame-to-frame chain covers it).
        check_s: Seconds between two registrations (a forced one, :meth:`check` with ``force``, excepted).
        min_inliers: RANSAC inliers a closure needs.
        min_overlap: Fraction of the keyframe's view that must be predicted, and measured, in the frame.
        max_correction: Largest correction accepted, in image widths (mean over the frame).
        n_features: ORB features per keyframe or registered frame.
        ransac_px: RANSAC threshold in working-image pixels.
        max_keyframes: Keyframes kept at most (about 24 KB each with ``refine``, 12 KB without); beyond it
            the oldest is dropped.
        work_width: The image given is halved until it is at most this wide before its features are found.
        refine: Keep each keyframe's image (a JPEG thumbnail, about 12 KB) and refine a closure on the two
            images (:func:`tracker.closerefine.refine_closure`); a closure the images do not confirm is
            rejected. False: the feature fit is the closure.
        store: Where the keyframes' features and thumbnails are kept (default: in memory); see
            :meth:`use_store`.

    Raises:
        ConfigError: A setting is out of range.
    """

    def __init__(
        self,
        spacing: float = 0.33,
        min_age_s: float = 2.0,
        check_s: float = 1.0,
        min_inliers: int = 40,
        min_overlap: float = 0.6,
        max_correction: float = 0.35,
        n_features: int = 300,
        ransac_px: float = 2.0,
        max_keyframes: int = 4000,
        work_width: int = 400,
        refine: bool = True,
        store: KeyframeStore | None = None,
    ) -> None:
        if spacing <= 0 or min_age_s < 0 or check_s < 0 or min_inliers < 6 or not 0 < min_overlap <= 1:
            raise ConfigError(
                "loop closing needs spacing > 0, min_age_s >= 0, check_s >= 0, min_inliers >= 6 and "
                "min_overlap in (0, 1]"
            )
        self.spacing = spacing
        self.min_age_s = min_age_s
        self.check_s = check_s
        self.min_inliers = min_inliers
        self.min_overlap = min_overlap
        self.max_correction = max_correction
        self.ransac_px = ransac_px
        self.max_keyframes = max_keyframes
        self.work_width = work_width
        self.refine = refine
        self._orb = cv2.ORB.create(nfeatures=n_features, fastThreshold=10, nlevels=4)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.store: KeyframeStore = store if store is not None else MemoryKeyframes()
        self.reset()

    def use_store(self, store: KeyframeStore) -> None:
        """Keep the keyframes' data in ``store`` from now on (before the walk's first keyframe).

        Raises:
            ValueError: Keyframes are already kept.
        """
        if self._keyframes:
            raise ValueError("the keyframe store can change only before the first keyframe")
        self.store = store

    def reset(self) -> None:
        """Forget the walk: keyframes, closures, pose and counters."""
        self.store.clear()
        self.closures: list[Closure] = []
        self.stats = LoopStats()
        self._keyframes: list[_Keyframe] = []
        self._pose: FloatArray = np.eye(3)  # the current frame's pixels -> row frame
        self._to_frame_cache: FloatArray | None = None  # its inverse, made when first needed
        self._frame = -1
        self._time = 0.0
        self._last_check = -np.inf
        self._next_search = 0.0  # no candidate search before this time (one found none)
        self._last_snap = 0.0
        self._checked = -1  # the frame last registered
        self._size: tuple[int, int] = (0, 0)
        # the keyframes' centres, times and poses in arrays that grow by doubling (row k: the k-th kept)
        self._centres: FloatArray = np.zeros((0, 2))
        self._times: FloatArray = np.zeros(0)
        self._poses: FloatArray = np.zeros((0, 3, 3))

    def release_keyframes(self) -> None:
        """Forget the keyframes but keep the closures and counters: the walk is over.

        The store becomes an empty in-memory one, so that the caller may close its own.
        """
        self.store = MemoryKeyframes()
        self._keyframes = []

    @property
    def keyframe_bytes(self) -> int:
        """Memory held by the keyframes: their data in the store's memory and about 200 bytes each."""
        return self.store.nbytes + 200 * len(self._keyframes)

    def advance(self, motion: FloatArray, dt: float, image_size: tuple[int, int]) -> None:
        """Move to the next frame: ``motion`` is the previous frame's pixels -> this frame's (3x3)."""
        self._frame += 1
        self._size = image_size
        if self._frame == 0:
            return
        self._time += dt
        try:
            inverse = np.linalg.inv(np.asarray(motion, np.float64))
        except np.linalg.LinAlgError:
            return
        if np.all(np.isfinite(inverse)):
            self._set_pose(self._pose @ inverse)

    def _centre(self, pose: FloatArray) -> FloatArray:
        w, h = self._size
        out: FloatArray = _apply(pose, np.array([[w / 2, h / 2]]))[0]
        return out

    def _index(self) -> tuple[FloatArray, FloatArray]:
        """The keyframes' centres (K, 2) and times (K,) (views of the growing arrays)."""
        n = len(self._keyframes)
        return self._centres[:n], self._times[:n]

    def _keep(self, key: _Keyframe) -> None:
        """Add a keyframe to the list and the arrays; beyond ``max_keyframes`` drop the oldest."""
        n = len(self._keyframes)
        self._centres = with_room(self._centres, n)
        self._times = with_room(self._times, n)
        self._poses = with_room(self._poses, n)
        self._keyframes.append(key)
        self._centres[n], self._times[n], self._poses[n] = key.centre, key.time, key.pose
        if n + 1 > self.max_keyframes:
            self.store.discard(self._keyframes.pop(0).handle)
            for a in (self._centres, self._times, self._poses):
                a[:n] = a[1 : n + 1]

    def _set_pose(self, pose: FloatArray) -> None:
        self._pose = pose
        self._to_frame_cache = None

    def _to_frame(self) -> FloatArray:
        """The row frame -> the current frame's pixels (the pose's inverse, made once a pose)."""
        cached = self._to_frame_cache
        if cached is None:
            cached = self._to_frame_cache = np.asarray(np.linalg.inv(self._pose), np.float64)
        return cached

    def _distances(self) -> FloatArray:
        """How far each keyframe's centre is from the current frame's, in the current frame's pixels.

        Not in row-frame pixels: over a long walk the chained pose drifts away from a similarity (its
        singular values part, by 1e5 after 27000 frames of the chained benchmark recording), and a
        distance in the row frame then no longer says how far the view has moved.
        """
        centres, _ = self._index()
        w, h = self._size
        return np.asarray(np.linalg.norm(_apply(self._to_frame(), centres) - (w / 2, h / 2), axis=1))

    def _wants_keyframe(self) -> bool:
        if not self._keyframes:
            return True
        return float(np.min(self._distances())) > self.spacing * self._size[0]

    def _candidate(self) -> tuple[_Keyframe, FloatArray] | None:
        """The old keyframe whose view the chain predicts to overlap this frame most, with the prediction."""
        if not self._keyframes:
            return None
        _, times = self._index()
        near = (times <= self._time - self.min_age_s) & (self._distances() < 1.5 * self._size[0])
        if not near.any():
            return None
        to_frame = self._to_frame()
        idx = np.flatnonzero(near)
        bound = None
        if len(idx) > SCREEN_ABOVE:  # many passes over this ground: an upper bound of each first
            bound = view_overlaps(to_frame @ self._poses[idx], self._size, SCREEN_SLACK_PX)
            keep = bound >= self.min_overlap
            order = np.argsort(-bound[keep], kind="stable")  # the most promising first
            idx, bound = idx[keep][order], bound[keep][order]
        best: tuple[float, _Keyframe, FloatArray] | None = None
        best_i = -1
        for j, i in enumerate(idx.tolist()):
            if bound is not None and best is not None and bound[j] < best[0]:
                break  # this one and every one after it: below the best even at their bound
            k = self._keyframes[i]
            predicted = to_frame @ k.pose  # keyframe pixels -> this frame's
            overlap = view_overlap(predicted, self._size)
            better = best is None or overlap > best[0] or (overlap == best[0] and i < best_i)
            if overlap >= self.min_overlap and better:  # ties: the oldest keyframe, as in index order
                best, best_i = (overlap, k, predicted), i
        return None if best is None else (best[1], best[2])

    def due(self, force: bool = False) -> bool:
        """Whether this frame should be given to :meth:`check` (a keyframe or a registration is due)."""
        if self._checked == self._frame or self._size[0] <= 0:
            return False
        if self._wants_keyframe():
            return True
        if not force and (self._time - self._last_check < self.check_s or self._time < self._next_search):
            return False
        if self._candidate() is not None:
            return True
        self._next_search = self._time + 0.2 * self.check_s  # none in view: look again a little later
        return False

    def check(
        self, prepare: Callable[[], tuple[Image, float] | None], force: bool = False
    ) -> Correction | None:
        """Keep this frame as a keyframe where due, and register it against an old keyframe where due.

        Args:
            prepare: Gives the grey working image and the factor from its pixels to full-resolution
                ones (None: no image); called only where features are needed.
            force: Register now even if the last registration was less than ``check_s`` ago (a proposal
                of the remembered bunches asks for it).

        Returns:
            The correction of an accepted closure, or None.
        """
        if not self.due(force):
            return None
        t0 = time.perf_counter()
        try:
            return self._check(prepare, force)
        finally:
            self.stats.seconds += time.perf_counter() - t0

    def _check(self, prepare: Callable[[], tuple[Image, float] | None], force: bool) -> Correction | None:
        self._checked = self._frame
        image = prepare()
        if image is None:
            return None
        gray, to_full = image
        while gray.shape[1] > self.work_width:  # features at about half the motion's working width
            gray = np.asarray(cv2.pyrDown(gray), np.uint8)
            to_full *= 2.0
        if min(gray.shape[:2]) < 32:
            return None
        kps, desc = self._orb.detectAndCompute(gray, None)
        if desc is None or len(kps) < self.min_inliers:
            return None
        pts = np.array([k.pt for k in kps], np.float32) * np.float32(to_full)
        desc = np.asarray(desc, np.uint8)
        out = None
        if force or self._time - self._last_check >= self.check_s:
            candidate = self._candidate()
            if candidate is not None:
                self._last_check = self._time
                out = self._register(candidate[0], candidate[1], pts, desc, (gray, to_full))
        if self._wants_keyframe():
            thumb = encode_thumbnail(gray) if self.refine else np.zeros(0, np.uint8)
            handle = self.store.put(KeyframeData(pts, desc, thumb))
            centre = self._centre(self._pose)
            self._keep(_Keyframe(self._frame, self._time, self._pose.copy(), centre, handle, to_full))
            self.stats.keyframes = len(self._keyframes)
        return out

    def _reject(self, reason: str) -> None:
        self.stats.rejected += 1
        self.stats.reasons[reason] = self.stats.reasons.get(reason, 0) + 1

    def _register(
        self,
        key: _Keyframe,
        predicted: FloatArray,
        pts: NDArray[np.float32],
        desc: NDArray[np.uint8],
        image: tuple[Image, float],
    ) -> Correction | None:
        gray, to_full = image
        self.stats.proposed += 1
        data = self.store.get(key.handle)
        pairs = self._matcher.knnMatch(data.descriptors, desc, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
        if len(good) < self.min_inliers:
            self._reject("too few matches")
            return None
        src = data.points[[m.queryIdx for m in good]]
        dst = pts[[m.trainIdx for m in good]]
        m, inl = cv2.estimateAffinePartial2D(  # a similarity: it extrapolates past a small overlap
            src,
            dst,
            method=cv2.RANSAC,
            ransacReprojThreshold=self.ransac_px * to_full,
            maxIters=2000,
            confidence=0.999,
            refineIters=10,
        )
        if m is None or inl is None or not np.all(np.isfinite(m)):
            self._reject("no transform")
            return None
        inliers = int(inl.sum())
        if inliers < self.min_inliers:
            self._reject("too few inliers")
            return None
        # a similarity, not the full affine of the frame-to-frame motion: over 81 accepted closures of both
        # varieties, an affine fitted to its inliers by least squares was further from the truth (mean 4.2
        # against 3.8 px)
        measured = np.vstack([m, [0.0, 0.0, 1.0]])
        scale = np.sqrt(abs(np.linalg.det(measured[:2, :2])))
        w, h = self._size
        grid = UNIT_GRID * (w, h)
        if not 0.5 <= scale <= 2.0 or view_overlap(measured, self._size) < self.min_overlap:
            self._reject("implausible transform")
            return None
        if self.refine:
            thumb = decode_thumbnail(data.thumb)
            refined = (
                None if thumb is None else refine_closure(thumb, key.thumb_scale, gray, to_full, measured)
            )
            if refined is None:
                self._reject("not confirmed by the images")
                return None
            measured = refined[0]
        correction = measured @ np.linalg.inv(predicted)  # predicted positions -> measured ones
        moved = float(np.mean(np.linalg.norm(_apply(correction, grid) - grid, axis=1)))
        if moved > self.max_correction * w:
            self._reject("disagrees with the predicted view")
            return None
        self.stats.accepted += 1
        self.closures.append(Closure(key.frame, self._frame, measured, inliers, moved))
        span = self._time - max(key.time, self._last_snap)
        self._set_pose(key.pose @ np.linalg.inv(measured))  # the frame's pose, from the map
        self._last_snap = self._time
        return Correction(correction, max(span, 1e-6))
