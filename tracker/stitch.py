"""Offline stitching: the tracklets of one bunch, split when it left the view and came back, joined.

The tracker runs online and causally; a whole recording allows more. Every frame's camera motion is
chained into a frame-to-row transform (the first frame's pixels), so that every matched box has a
position in one row frame. Bunches do not move, so two tracklets whose row-frame positions coincide,
with consistent sizes, and which were never matched in the same frame, are one bunch. Tracklets are
linked end to start by one global assignment (the Hungarian algorithm on the row-frame distances),
links form chains, and each chain takes its first tracklet's id. Every merge is recorded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.errors import InputError
from tracker.lsap import linear_sum_assignment
from tracker.rowframe import AnyFloats, RowFrame, float_boxes

__all__ = ["Merge", "RowFrame", "StitchResult", "stitch"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Merge:
    """One tracklet joined to another.

    Attributes:
        kept: The id that stays (the chain's first tracklet).
        merged: The id that became ``kept``.
        distance: Their row-frame distance in mean box sizes.
        gap_frames: Frames between the end of the earlier tracklet and the start of the later one.
    """

    kept: int
    merged: int
    distance: float
    gap_frames: int


@dataclass(frozen=True)
class StitchResult:
    """What stitching decided.

    Attributes:
        final_id: Each tracklet id's final id (its own where it was not merged).
        merges: Every merge, in the order of the chains.
        tracks_before: Tracklet ids given.
        tracks_after: Distinct final ids.
    """

    final_id: dict[int, int]
    merges: list[Merge]
    tracks_before: int
    tracks_after: int


@dataclass
class _Tracklet:
    id: int
    first: int
    last: int
    position: FloatArray  # median row-frame [xc, yc, w, h] of its whole boxes (of all, where none is)
    frames: NDArray[
        np.int64
    ]  # its frames, sorted, distinct (an array: a set per tracklet costs ~100 B a box)
    cut: bool  # every box touched the image border: position and size are those of a part


def _tracklets(
    frames: NDArray[np.int64], ids: NDArray[np.int64], boxes: AnyFloats, row: RowFrame
) -> list[_Tracklet]:
    out = []
    positions = row.to_row(frames, boxes) if len(frames) else np.zeros((0, 4))
    border = row.at_border(frames, boxes)
    # the boxes of each id, in their order (a stable sort: one pass, not one scan of all boxes per id)
    order = np.argsort(ids, kind="stable")
    tids, starts = np.unique(ids[order], return_index=True)
    ends = np.append(starts[1:], len(ids)) if len(starts) else starts
    for tid, start, end in zip(tids.tolist(), starts.tolist(), ends.tolist(), strict=True):
        sel = order[start:end]
        whole = sel[~border[sel]]
        fs = frames[sel]
        position = np.median(positions[whole if len(whole) else sel], axis=0)
        out.append(_Tracklet(int(tid), int(fs.min()), int(fs.max()), position, np.unique(fs), not len(whole)))
    return out


def _share(a: NDArray[np.int64], b: NDArray[np.int64]) -> bool:
    """Whether two sorted arrays of distinct frames have a frame in common."""
    if not len(a) or not len(b) or a[-1] < b[0] or b[-1] < a[0]:
        return False
    small, big = (a, b) if len(a) <= len(b) else (b, a)
    at = np.minimum(np.searchsorted(big, small), len(big) - 1)
    return bool(np.any(big[at] == small))


def _iou(a: FloatArray, b: FloatArray) -> float:
    """IoU of two [xc, yc, w, h] boxes."""
    iw = min(a[0] + a[2] / 2, b[0] + b[2] / 2) - max(a[0] - a[2] / 2, b[0] - b[2] / 2)
    ih = min(a[1] + a[3] / 2, b[1] + b[3] / 2) - max(a[1] - a[3] / 2, b[1] - b[3] / 2)
    inter = max(iw, 0.0) * max(ih, 0.0)
    return float(inter / max(a[2] * a[3] + b[2] * b[3] - inter, 1e-9))


_BLOCK = 64  # tracklets tested at once against those within reach (27000 frames: +25 MB at 64, +80 at 256)


def _candidates(
    tracklets: Sequence[_Tracklet], max_distance: float, max_size_ratio: float, overlap_iou: float
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """Every allowed link a -> b (tracklet indexes) and its row-frame distance, as sparse arrays.

    The tests of :func:`stitch` are made for a block of ``a`` at a time, against the ``b`` near enough
    along the row to pass them, so that an hour of recording (thousands of tracklets) needs neither an
    n x n matrix nor n x n tests; few pairs pass them.
    """
    n = len(tracklets)
    if not n:
        return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0)
    pos = np.array([t.position for t in tracklets])  # (n, 4) row-frame [xc, yc, w, h]
    first = np.array([t.first for t in tracklets])
    last = np.array([t.last for t in tracklets])
    cut = np.array([t.cut for t in tracklets])
    # a link needs |dx| < max_distance * (a size no larger than the wider box): only the tracklets within
    # that reach along x of a block (sorted by x) are tested against it
    widest = float(np.nanmax(pos[:, 2]))
    reach = max_distance * max(widest, 1e-9) * (1 + 1e-9) + 1e-9
    by_x = np.argsort(pos[:, 0], kind="stable")
    xs = pos[by_x, 0]
    bounded = bool(np.isfinite(reach) and np.all(np.isfinite(xs)))  # else every block meets every tracklet
    found_a, found_b, found_d = [], [], []
    for lo in range(0, n, _BLOCK):
        block = by_x[lo : lo + _BLOCK]
        if bounded:
            j0 = int(np.searchsorted(xs, xs[lo] - reach, side="left"))
            j1 = int(np.searchsorted(xs, xs[min(n, lo + _BLOCK) - 1] + reach, side="right"))
            window = by_x[j0:j1]
        else:
            window = by_x
        p, c, q, e = pos[block], cut[block], pos[window], cut[window]
        part = c[:, None] | e[None, :]  # [a, b] one of them is only a part of its bunch
        size = np.where(
            part[:, :, None],
            np.maximum(p[:, None, 2:], q[None, :, 2:]),
            (p[:, None, 2:] + q[None, :, 2:]) / 2,
        )  # [a, b] the size their distance is measured in
        ratio = q[None, :, 2:] / np.maximum(p[:, None, 2:], 1e-9)  # b's size over a's
        d = np.linalg.norm((p[:, None, :2] - q[None, :, :2]) / np.maximum(size, 1e-9), axis=2)
        # a -> b: b starts after a does (a world-memory tracklet can span b's frames, with gaps where b
        # was seen); never two tracklets matched in one frame
        ok = first[window][None, :] > first[block][:, None]
        sizes_ok = np.all((ratio <= max_size_ratio) & (ratio >= 1 / max_size_ratio), axis=2)
        sizes_ok |= e[None, :] & ~c[:, None] & np.all(ratio <= max_size_ratio, axis=2)  # b a part of a
        sizes_ok |= c[:, None] & ~e[None, :] & np.all(ratio >= 1 / max_size_ratio, axis=2)  # a of b
        sizes_ok |= c[:, None] & e[None, :]  # two parts: their sizes say nothing
        ok &= sizes_ok
        ok &= d < max_distance
        ia, ib = np.nonzero(ok)
        keep = np.ones(len(ia), bool)
        for k, (i, j) in enumerate(zip(ia.tolist(), ib.tolist(), strict=True)):
            a, b = int(block[i]), int(window[j])
            if last[a] < first[b]:
                continue
            # alive at the same time: never matched in one frame, and (seen without drift between them)
            # their boxes must overlap as a track and its detection do
            if _share(tracklets[a].frames, tracklets[b].frames) or (
                not part[i, j] and _iou(pos[a], pos[b]) < overlap_iou
            ):
                keep[k] = False
        found_a.append(block[ia[keep]])
        found_b.append(window[ib[keep]])
        found_d.append(d[ia[keep], ib[keep]])
    return np.concatenate(found_a), np.concatenate(found_b), np.concatenate(found_d)


def _assign(src: NDArray[np.intp], dst: NDArray[np.intp], dist: FloatArray) -> list[tuple[float, int, int]]:
    """The links of one global assignment: the most links, then the least summed distance.

    That is what the Hungarian algorithm gives on the n x n matrix of distances with a prohibitive cost
    where no link is allowed; the allowed links fall apart into small connected groups, each solved on
    its own sub-matrix, which gives the same optimum without the n x n matrix.
    """
    if not len(src):
        return []
    from scipy.sparse import coo_matrix  # scipy.sparse is loaded already (the pose graph); csgraph is
    from scipy.sparse.csgraph import connected_components  # not, and only stitching needs it

    # connected groups of the bipartite graph (a as a left node, b as a right one)
    left, right = np.unique(src), np.unique(dst)
    li, ri = np.searchsorted(left, src), np.searchsorted(right, dst) + len(left)
    nodes = len(left) + len(right)
    graph = coo_matrix((np.ones(len(src)), (li, ri)), shape=(nodes, nodes))
    _, labels = connected_components(graph, directed=False)
    group = labels[li]
    big = 1e9
    links: list[tuple[float, int, int]] = []
    order = np.argsort(group, kind="stable")
    bounds = np.flatnonzero(np.diff(group[order])) + 1
    for edges in np.split(order, bounds):
        if len(edges) == 1:
            e = int(edges[0])
            links.append((float(dist[e]), int(src[e]), int(dst[e])))
            continue
        rows, r_at = np.unique(src[edges], return_inverse=True)
        cols, c_at = np.unique(dst[edges], return_inverse=True)
        cost = np.full((len(rows), len(cols)), big)
        cost[r_at, c_at] = dist[edges]
        picked_r, picked_c = linear_sum_assignment(cost)
        links.extend(
            (float(cost[r, c]), int(rows[r]), int(cols[c]))
            for r, c in zip(picked_r, picked_c, strict=True)
            if cost[r, c] < big
        )
    return links


def stitch(
    frames: NDArray[np.int64],
    ids: NDArray[np.int64],
    boxes: AnyFloats,
    row: RowFrame,
    max_distance: float = 1.0,
    max_size_ratio: float = 2.0,
    overlap_iou: float = 0.2,
) -> StitchResult:
    """Join the tracklets that are one bunch.

    Args:
        frames: (N,) 0-based frame of each matched box (coasting boxes left out).
        ids: (N,) track id of each box.
        boxes: (N, 4) [x1, y1, x2, y2] in that frame's pixels.
        row: The recording's row frame (one :meth:`RowFrame.add` per frame).
        max_distance: Largest row-frame distance between two tracklets' median centres, in mean box
            sizes (width and height each), for them to be one bunch. A tracklet's position is the median
            of its boxes that the image border does not cut; one seen only cut is a part of its bunch:
            its distance to another is in the larger of their sizes, and it may be smaller than a whole
            one by any ratio (not larger); two parts are compared by position only.
        max_size_ratio: Largest ratio of their row-frame widths (and heights).
        overlap_iou: Smallest row-frame IoU of two whole tracklets alive at the same time (one remembered
            across the other's frames) for them to be one bunch; the tracker's own ``iou_threshold``.

    Returns:
        The final id of every tracklet and the merges.

    Raises:
        InputError: The arrays do not fit, or a frame has no motion in ``row``.
    """
    frames = np.asarray(frames, dtype=np.int64).reshape(-1)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    boxes = float_boxes(boxes)  # float32 stays: the row frame widens it a chunk at a time
    if not len(frames) == len(ids) == len(boxes):
        raise InputError("frames, ids and boxes must have one entry per box")
    if len(frames) and (frames.min() < 0 or frames.max() >= len(row)):
        raise InputError(f"a box's frame is outside the row frame's {len(row)} frames")
    tracklets = _tracklets(frames, ids, boxes, row)
    n = len(tracklets)
    src, dst, dist = _candidates(tracklets, max_distance, max_size_ratio, overlap_iou)
    parent = list(range(n))
    members = {i: t.frames for i, t in enumerate(tracklets)}  # a chain's frames (merged: a new array)

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    links = sorted(_assign(src, dst, dist), key=lambda x: (tracklets[x[1]].first, x[1]))
    merges = []
    for d, a, b in links:
        ra, rb = root(a), root(b)
        if ra == rb or _share(members[ra], members[rb]):  # never two boxes of one bunch in one frame
            continue
        parent[rb] = ra
        members[ra] = np.union1d(members[ra], members.pop(rb))
        merges.append(Merge(tracklets[ra].id, tracklets[b].id, d, tracklets[b].first - tracklets[a].last))
    final = {t.id: tracklets[root(i)].id for i, t in enumerate(tracklets)}
    return StitchResult(final, merges, n, len(set(final.values())))
