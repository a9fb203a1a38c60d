"""What a loop closure is and what it changes: the closure, the correction, the counters.

:class:`tracker.loops.LoopCloser` finds them; :func:`tracker.posegraph.align_poses` spreads them over the
walk; the tracker moves its remembered tracks by :func:`corrected_centres`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["Closure", "Correction", "LoopStats", "apply_transform", "corrected_centres"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Closure:
    """One loop closure, verified by the image.

    Attributes:
        keyframe: 0-based tracker frame index of the keyframe.
        frame: 0-based tracker frame index of the frame registered against it.
        matrix: 3x3 affine transform from the keyframe's pixels to the frame's.
        inliers: RANSAC inliers of the fit.
        correction_px: Mean distance, over the frame, between where the chained motion and the closure
            put the keyframe's view: the drift the closure corrects.
    """

    keyframe: int
    frame: int
    matrix: FloatArray
    inliers: int
    correction_px: float


@dataclass(frozen=True)
class Correction:
    """What an accepted closure changes in the current frame.

    Attributes:
        matrix: 3x3 transform from where the chained motion predicts a remembered point in this frame to
            where the closure puts it.
        span_s: Seconds of walk the error built up over: a track last matched that long ago (or longer)
            takes the whole correction, a track matched just now none of it.
    """

    matrix: FloatArray
    span_s: float


@dataclass
class LoopStats:
    """Counters of one walk's loop closing (they live on the instance).

    Attributes:
        keyframes: Keyframes kept.
        proposed: Frames registered against an old keyframe (its predicted view overlapped).
        accepted: Registrations accepted as closures.
        rejected: Registrations the image did not confirm.
        seconds: Time spent on features, registration and keyframes.
        reasons: The rejected registrations, counted by why the image did not confirm them.
    """

    keyframes: int = 0
    proposed: int = 0
    accepted: int = 0
    rejected: int = 0
    seconds: float = 0.0
    reasons: dict[str, int] = field(default_factory=dict)


def apply_transform(m: FloatArray, pts: FloatArray) -> FloatArray:
    """Points (N, 2) mapped by the 3x3 transform ``m`` (affine or projective)."""
    p = pts @ m[:2, :2].T + m[:2, 2]
    if m[2, 0] == 0.0 and m[2, 1] == 0.0 and m[2, 2] == 1.0:  # affine
        return p
    w = pts @ m[2, :2] + m[2, 2]
    return p / np.where(np.abs(w) < 1e-12, 1e-12, w)[:, None]


def corrected_centres(centres: FloatArray, since_s: FloatArray, correction: Correction) -> FloatArray:
    """Track centres moved by a closure's correction, each as far as its own drift built up.

    A track last matched ``correction.span_s`` ago or earlier was carried by the whole drifted chain and
    takes the whole correction; one matched just now takes none; in between, the share of the span (the
    chain's error grows with the frames it was carried over, as a pose graph would spread it).

    Args:
        centres: (N, 2) track centres in the current frame's pixels, as the chained motion put them.
        since_s: (N,) seconds since each track's last match.
        correction: The accepted closure's correction.

    Returns:
        The (N, 2) corrected centres.
    """
    c = np.asarray(centres, np.float64).reshape(-1, 2)
    share = np.clip(np.asarray(since_s, np.float64) / correction.span_s, 0.0, 1.0)
    out: FloatArray = c + share[:, None] * (apply_transform(correction.matrix, c) - c)
    return out


# a 5x5 grid over the unit square: predicted and measured overlaps, and the size of a correction
_U, _V = np.meshgrid(np.linspace(0.0, 1.0, 5), np.linspace(0.0, 1.0, 5))
UNIT_GRID = np.stack([_U.ravel(), _V.ravel()], axis=1)


def _inside(pts: FloatArray, size: tuple[int, int]) -> float:
    w, h = size
    ok = (pts[:, 0] >= 0) & (pts[:, 0] <= w) & (pts[:, 1] >= 0) & (pts[:, 1] <= h)
    return float(ok.mean())


def view_overlap(key_to_frame: FloatArray, size: tuple[int, int]) -> float:
    """How much two views of one size overlap: the larger of the shares of each inside the other.

    A zoomed-in frame sees only a part of its keyframe's view, and all of itself inside that view.
    """
    grid = UNIT_GRID * size
    there = _inside(apply_transform(key_to_frame, grid), size)
    back = _inside(apply_transform(np.asarray(np.linalg.inv(key_to_frame), np.float64), grid), size)
    return max(there, back)


SCREEN_ABOVE = 8
"""Near keyframes above which the candidates' overlaps are first screened all at once."""
SCREEN_SLACK_PX = 1e-6
"""How far outside the image a screened grid point may fall and still count: far above the rounding by
which the screen's arithmetic and :func:`view_overlap`'s differ, so the screen never gives less."""


def view_overlaps(key_to_frame: FloatArray, size: tuple[int, int], slack: float = 0.0) -> FloatArray:
    """:func:`view_overlap` of many (K, 3, 3) transforms at once.

    With ``slack`` (pixels) a grid point that far outside the image still counts: with
    :data:`SCREEN_SLACK_PX`, each value is at least :func:`view_overlap`'s (an upper bound to screen by).
    """
    grid = UNIT_GRID * size
    lo, hi_x, hi_y = -slack, size[0] + slack, size[1] + slack

    def inside(m: FloatArray) -> FloatArray:
        p = np.einsum("kab,gb->kga", m[:, :2, :2], grid) + m[:, None, :2, 2]
        w = np.einsum("kb,gb->kg", m[:, 2, :2], grid) + m[:, None, 2, 2]
        p = p / np.where(np.abs(w) < 1e-12, 1e-12, w)[:, :, None]
        ok = (p[..., 0] >= lo) & (p[..., 0] <= hi_x) & (p[..., 1] >= lo) & (p[..., 1] <= hi_y)
        out: FloatArray = ok.mean(axis=1)
        return out

    return np.maximum(inside(key_to_frame), inside(np.asarray(np.linalg.inv(key_to_frame), np.float64)))
