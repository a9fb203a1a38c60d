"""How consistent a walk's row frame is: drift, loop error and loop closures against the true motion.

- drift: per frame, the mean distance (first-frame pixels, a 17x10 grid of the frame) between where the
  estimated and the true poses put the frame's points in the row frame;
- loop error (what counting needs, unlike drift along a straight walk): for every pair of frames more
  than ``min_gap_s`` apart whose true views overlap by at least ``min_overlap``, the error of their
  relative transform in the row frame against the truth (mean over a 17x10 grid of the later frame, in
  its pixels);
- a closure is false where its transform is farther from the truth than ``tolerance`` (the same mean).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tracker import Closure, align_poses

_XS, _YS = np.meshgrid(np.linspace(0, 1, 17), np.linspace(0, 1, 10))
_GRID = np.stack([_XS.ravel(), _YS.ravel()], axis=1)


def chain(motions: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Every frame's pose (its pixels -> the first frame's) from previous -> current motions."""
    out, to_frame = [], np.eye(3)
    for k, m in enumerate(motions):
        if k:
            to_frame = np.asarray(m, float) @ to_frame
        out.append(np.linalg.inv(to_frame))
    return out


def aligned(
    motions: Sequence[np.ndarray], closures: Sequence[Closure], size: tuple[int, int]
) -> tuple[list[np.ndarray], float, int]:
    """The poses after the global alignment, its seconds and the closures it dropped."""
    res = align_poses(chain(motions), closures, [size] * len(motions))
    return res.poses, res.seconds, len(res.dropped)


def _map(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = pts @ m[:2, :2].T + m[:2, 2]
    w = pts @ m[2, :2] + m[2, 2]
    return p / w[:, None]


def _map_many(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``_map`` over (J, G, 2) points."""
    p = np.einsum("ab,jgb->jga", m[:2, :2], pts) + m[:2, 2]
    w = np.einsum("b,jgb->jg", m[2, :2], pts) + m[2, 2]
    return p / w[..., None]


def drift(est: Sequence[np.ndarray], true: Sequence[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """Per frame, the row-frame distance of the estimated and true positions of its grid points."""
    g = _GRID * size
    pairs = zip(est, true, strict=True)
    return np.array([np.linalg.norm(_map(a, g) - _map(b, g), axis=1).mean() for a, b in pairs])


def loop_error(
    est: Sequence[np.ndarray],
    true: Sequence[np.ndarray],
    size: tuple[int, int],
    fps: float,
    min_gap_s: float = 2.0,
    min_overlap: float = 0.3,
) -> np.ndarray:
    """Every qualifying pair's relative-transform error (later frame's pixels), as a flat array."""
    g = _GRID * size
    w, h = size
    n = len(est)
    gap = max(1, round(min_gap_s * fps))
    est_inv = [np.linalg.inv(p) for p in est]
    true_inv = [np.linalg.inv(p) for p in true]
    # every frame's grid in the row frame, estimated and true: (N, G, 2)
    est_row = np.stack([_map(p, g) for p in est])
    true_row = np.stack([_map(p, g) for p in true])
    out = []
    for i in range(n - gap):  # i the earlier frame, j = i + gap ... the later
        js = np.arange(i + gap, n)
        t_in_i = _map_many(true_inv[i], true_row[js])
        e_in_i = _map_many(est_inv[i], est_row[js])
        inside = (
            (t_in_i[..., 0] >= 0) & (t_in_i[..., 0] <= w) & (t_in_i[..., 1] >= 0) & (t_in_i[..., 1] <= h)
        )
        ok = inside.mean(axis=1) >= min_overlap
        if ok.any():
            out.append(np.linalg.norm(e_in_i[ok] - t_in_i[ok], axis=2).mean(axis=1))
    return np.concatenate(out) if out else np.zeros(0)


def closure_errors(
    closures: Sequence[Closure], true: Sequence[np.ndarray], size: tuple[int, int]
) -> np.ndarray:
    """Each closure's error against the true keyframe -> frame transform (frame pixels, grid mean)."""
    g = _GRID * size
    out = []
    for c in closures:
        truth = np.linalg.inv(true[c.frame]) @ true[c.keyframe]
        out.append(np.linalg.norm(_map(c.matrix, g) - _map(truth, g), axis=1).mean())
    return np.array(out)


def stats(values: np.ndarray) -> str:
    """median / p95 / max, or a dash for none."""
    if not len(values):
        return "-"
    return f"{np.median(values):.1f} / {np.percentile(values, 95):.1f} / {values.max():.1f}"
