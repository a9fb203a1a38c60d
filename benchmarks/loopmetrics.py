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

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agrisort_logs.mot import SequenceInfo
from tracker import Closure, LoopStats, align_poses


@dataclass(frozen=True)
class WalkLoops:
    """What one run of the default preset gave for the row frame: its motions, closures and counters."""

    motions: list[np.ndarray]
    closures: list[Closure]
    stats: LoopStats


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


def bunch_width(sequence: Path) -> float:
    """The median ground-truth box width of a rendered sequence (gt/gt.txt), in pixels."""
    gt = np.loadtxt(sequence / "gt" / "gt.txt", delimiter=",", ndmin=2)
    return float(np.median(gt[gt[:, 6] != 0, 4]))


def print_row_frame(infos: Sequence[SequenceInfo], walks: dict[str, WalkLoops]) -> None:
    """Per sequence: the row frame before and after the global alignment, and the loop closures."""
    print(
        "\nThe row frame of the default preset, before -> after the global alignment, against the true "
        "motion (drift: first-frame pixels; loop error: pairs of frames > 2 s apart whose true views "
        "overlap >= 30%, their relative transform's error in the later frame's pixels; target: p95 under "
        "10% of the median bunch width; a closure is false past the same; median / p95 / max)\n"
    )
    print(
        "| sequence | drift before | drift after | loop error before | loop error after | 10% bunch | "
        "keyframes | closures proposed / accepted / rejected | false accepted | dropped by alignment | "
        "loops ms | alignment ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for info in infos:
        walk = walks.get(info.name)
        if walk is None:
            continue
        size = (info.width, info.height)
        true_motion = np.loadtxt(info.path / "camera" / "homographies.txt", delimiter=",")[:, 1:]
        truth = chain(true_motion.reshape(-1, 3, 3))
        before = chain(walk.motions)
        t0 = time.perf_counter()
        res = align_poses(before, walk.closures, [size] * len(before))
        align_ms = (time.perf_counter() - t0) * 1e3
        tol = 0.1 * bunch_width(info.path)
        errors = closure_errors(walk.closures, truth, size)
        s = walk.stats
        print(
            f"| {info.name} | {stats(drift(before, truth, size))} | {stats(drift(res.poses, truth, size))} | "
            f"{stats(loop_error(before, truth, size, info.frame_rate))} | "
            f"{stats(loop_error(res.poses, truth, size, info.frame_rate))} | {tol:.1f} | {s.keyframes} | "
            f"{s.proposed} / {s.accepted} / {s.rejected} | {int((errors > tol).sum())} | "
            f"{len(res.dropped)} | {s.seconds * 1e3:.0f} | {align_ms:.0f} |"
        )
