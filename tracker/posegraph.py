"""The global alignment of a walk: a sparse least-squares pose graph.

Every frame's transform to the row frame comes from the frame-to-frame motions and the verified loop
closures together.
Chained motion gives each frame t a pose P_t (its pixels -> the row frame). The alignment solves for a
small affine correction D_t of each pose, in the row frame, so that the aligned poses D_t P_t keep every
frame-to-frame motion (D_{t-1} and D_t move the frame's points alike) and honour every closure (the
keyframe's pose and the frame's put the frame's points in the same place). Every residual is linear in
the corrections, so the problem is one sparse linear least-squares solve. A closure that the solution
cannot honour (its residual far above the others') is dropped and the graph solved again: one false
closure must not bend the whole walk.

Long walks are solved on every ``stride``-th frame (at most ``max_nodes`` nodes); the frames between
two nodes take the corrections interpolated between them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import spsolve

from tracker.closures import Closure

__all__ = ["Alignment", "align_poses"]

FloatArray = NDArray[np.float64]

_BLOCK = 16384  # frames whose aligned poses are made at once

_GRID = np.array([[u, v] for v in (0.0, 0.5, 1.0) for u in (0.0, 0.5, 1.0)])  # of the unit square


@dataclass(frozen=True)
class Alignment:
    """What the global alignment did.

    Attributes:
        poses: (N, 3, 3): every frame's aligned transform, its pixels -> the row frame.
        used: Closures honoured by the solution.
        dropped: Closures dropped because the solution could not honour them (their indices).
        residual_px: Each used closure's mean residual after the solve, in row-frame pixels.
        seconds: Time the solve took.
    """

    poses: FloatArray
    used: int
    dropped: list[int]
    residual_px: list[float]
    seconds: float


def _points(pose: FloatArray, pts: FloatArray) -> FloatArray:
    p = pts @ pose[:2, :2].T + pose[:2, 2]
    w = pts @ pose[2, :2] + pose[2, 2]
    out: FloatArray = p / np.where(np.abs(w) < 1e-12, 1e-12, w)[:, None]
    return out


def _points_many(poses: FloatArray, pts: FloatArray) -> FloatArray:
    """``_points`` for (M, 3, 3) poses and their (M, G, 2) points at once."""
    p = np.einsum("mab,mgb->mga", poses[:, :2, :2], pts) + poses[:, None, :2, 2]
    w = np.einsum("mb,mgb->mg", poses[:, 2, :2], pts) + poses[:, None, 2, 2]
    out: FloatArray = p / np.where(np.abs(w) < 1e-12, 1e-12, w)[..., None]
    return out


def _design(q: FloatArray, origin: FloatArray, scale: float) -> FloatArray:
    """(2n, 6) rows of D(q) - q in the node's six unknowns [a, b, tx, c, d, ty] for points q (n, 2)."""
    u = (q - origin) / scale
    rows = np.zeros((2 * len(q), 6))
    rows[0::2, 0], rows[0::2, 1], rows[0::2, 2] = u[:, 0], u[:, 1], 1.0
    rows[1::2, 3], rows[1::2, 4], rows[1::2, 5] = u[:, 0], u[:, 1], 1.0
    return rows


def align_poses(
    poses: Sequence[FloatArray] | FloatArray,
    closures: Sequence[Closure],
    image_sizes: Sequence[tuple[float, float]] | FloatArray,
    closure_weight: float = 1.0,
    max_residual_px: float = 8.0,
    max_nodes: int = 5000,
    linear_prior: float = 0.1,
) -> Alignment:
    """Align a walk's chained poses with its loop closures.

    Args:
        poses: Every frame's chained 3x3 transform, its pixels -> the row frame (frame 0: the identity);
            a sequence of 3x3 arrays or one (N, 3, 3) array.
        closures: The walk's verified closures (:class:`tracker.closures.Closure`).
        image_sizes: Every frame's (width, height) (inf where unknown: a 1280x720 frame is assumed).
        closure_weight: Weight of a closure's residual against one frame-to-frame motion's.
        max_residual_px: A closure whose residual after the solve is above this (and above three times
            the median) is dropped and the graph solved again.
        max_nodes: Most frames solved for; longer walks are solved on every ``stride``-th frame.
        linear_prior: Weight that keeps each correction's linear part (rotation, scale, shear) near
            zero, against one pixel of residual per unit of it times the image width. Residuals are
            measured in row-frame pixels, which shrink with the map: without this, a slow shrinking of
            the whole walk would honour every closure for free.

    Returns:
        The aligned poses and what the solve did. Without closures the poses come back unchanged.
    """
    t0 = time.perf_counter()
    n = len(poses)
    chained = np.array(poses, np.float64).reshape(-1, 3, 3)  # a copy: the caller's poses stay as they were
    if n < 2 or not closures:
        return Alignment(chained, 0, [], [], time.perf_counter() - t0)
    sizes = np.array(image_sizes, float).reshape(-1, 2)
    sizes[~np.isfinite(sizes).all(axis=1)] = (1280.0, 720.0)
    stride = max(1, int(np.ceil(n / max_nodes)))
    nodes = np.arange(0, n, stride)
    if nodes[-1] != n - 1:
        nodes = np.append(nodes, n - 1)
    node_of = np.minimum(np.searchsorted(nodes, np.arange(n), side="right") - 1, len(nodes) - 1)
    scale = float(np.median(sizes[:, 0]))
    node_poses = chained[nodes]
    origin = _points_many(node_poses, (_GRID[4] * sizes[nodes])[:, None, :])[:, 0]  # node centres in the row
    active = list(range(len(closures)))
    dropped: list[int] = []
    while True:
        corr, residual = _solve(
            chained, closures, active, nodes, origin, sizes, scale, closure_weight, linear_prior
        )
        worst = int(np.argmax(residual)) if len(residual) else -1
        limit = max(max_residual_px, 3.0 * float(np.median(residual))) if len(residual) else 0.0
        if worst < 0 or residual[worst] <= limit or len(active) == 1:
            if worst >= 0 and residual[worst] > limit:  # the only closure left is not honoured either
                dropped.append(active.pop())
                corr, residual = np.zeros((len(nodes), 6)), np.zeros(0)
            break
        dropped.append(active.pop(worst))
    mats = np.stack([_correction_matrix(corr[j], origin[j], scale) for j in range(len(nodes))])
    # between two nodes the corrections are interpolated, a block of frames at a time (all at once, an
    # hour of frames would gather five (N, 3, 3) arrays: 40 MB for a moment)
    aligned = np.empty_like(chained)
    for lo in range(0, n, _BLOCK):
        at = node_of[lo : lo + _BLOCK]
        nxt = np.minimum(at + 1, len(nodes) - 1)
        span = (nodes[nxt] - nodes[at]).astype(np.float64)
        frames = np.arange(lo, lo + len(at))
        a = np.where(span > 0, (frames - nodes[at]) / np.where(span > 0, span, 1.0), 0.0)
        d = (1 - a)[:, None, None] * mats[at] + a[:, None, None] * mats[nxt]
        aligned[lo : lo + len(at)] = np.einsum("nab,nbc->nac", d, chained[lo : lo + len(at)])
    return Alignment(aligned, len(active), sorted(dropped), residual.tolist(), time.perf_counter() - t0)


def _correction_matrix(c: FloatArray, origin: FloatArray, scale: float) -> FloatArray:
    """The 3x3 D with D(q) = q + A (q - origin) / scale + t for unknowns c = [a, b, tx, c, d, ty]."""
    a = np.array([[c[0], c[1]], [c[3], c[4]]]) / scale
    d = np.eye(3)
    d[:2, :2] += a
    d[:2, 2] = np.array([c[2], c[5]]) - a @ origin
    return d


def _solve(
    chained: FloatArray,
    closures: Sequence[Closure],
    active: list[int],
    nodes: NDArray[np.int64],
    origin: FloatArray,
    sizes: FloatArray,
    scale: float,
    closure_weight: float,
    linear_prior: float,
) -> tuple[FloatArray, FloatArray]:
    """One least-squares solve: the nodes' corrections (M, 6) and each active closure's residual (px)."""
    m = len(nodes)
    rows: list[NDArray[np.int64]] = []
    cols: list[NDArray[np.int64]] = []
    vals: list[FloatArray] = []
    rhs: list[FloatArray] = []
    count = 0

    def add(block: FloatArray, node: int, r0: int, sign: float, weight: float) -> None:
        r = np.repeat(np.arange(r0, r0 + len(block)), 6)
        c = np.tile(np.arange(6 * node, 6 * node + 6), len(block))
        rows.append(r)
        cols.append(c)
        vals.append(sign * weight * block.ravel())

    # frame-to-frame: node j-1 and node j move node j's points alike (their weight: one over the number of
    # frames between them, as the chain's error grows with them); built for all nodes at once
    if m > 1:
        later = nodes[1:]
        poses = chained[later]  # (m-1, 3, 3)
        pts = _GRID[None] * sizes[later][:, None, :]  # (m-1, G, 2): each frame's grid
        q = _points_many(poses, pts)
        w = 1.0 / np.sqrt(np.diff(nodes).astype(np.float64))
        g = q.shape[1]
        r0 = np.arange(m - 1)[:, None] * (2 * g)  # each pair's first row
        for node_of_pair, sign in ((np.arange(m - 1), 1.0), (np.arange(1, m), -1.0)):
            u = (q - origin[node_of_pair][:, None, :]) / scale  # (m-1, G, 2)
            # rows 2k: [u0, u1, 1] in the node's columns 0-2; rows 2k+1: the same in columns 3-5
            r = r0[:, :, None] + 2 * np.arange(g)[None, :, None] + np.array([0, 1])[None, None, :]
            rr = np.repeat(r[..., None], 3, axis=3)  # (m-1, G, 2, 3)
            base = 6 * node_of_pair[:, None, None, None] + np.array([[0, 1, 2], [3, 4, 5]])[None, None]
            cc = np.broadcast_to(base, rr.shape)
            v = np.concatenate([u, np.ones((*u.shape[:2], 1))], axis=2)[:, :, None, :]  # (m-1, G, 1, 3)
            vv = np.broadcast_to(v, rr.shape) * (sign * w)[:, None, None, None]
            rows.append(rr.ravel())
            cols.append(cc.ravel())
            vals.append(vv.ravel())
        count = 2 * g * (m - 1)
        rhs.append(np.zeros(count))
    spans = []
    node_of = np.searchsorted(nodes, np.arange(len(chained)), side="right") - 1
    for i in active:
        cl = closures[i]
        g = _GRID * sizes[cl.frame]
        a = _points(chained[cl.keyframe] @ np.linalg.inv(cl.matrix), g)  # the frame's points by the keyframe
        b = _points(chained[cl.frame], g)  # by the chain
        jk, jf = int(node_of[cl.keyframe]), int(node_of[cl.frame])
        add(_design(a, origin[jk], scale), jk, count, 1.0, closure_weight)
        add(_design(b, origin[jf], scale), jf, count, -1.0, closure_weight)
        rhs.append(-closure_weight * (a - b).ravel())
        spans.append((count, a, b, jk, jf))
        count += 2 * len(g)
    # the first node is the row frame's origin (its columns dropped); every other correction's linear
    # part is pulled to zero (see linear_prior), its translation faintly, which keeps the system regular
    # where nothing constrains it
    jac = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(count, 6 * m)
    )[:, 6:]
    diag = np.tile([linear_prior**2, linear_prior**2, 1e-6, linear_prior**2, linear_prior**2, 1e-6], m - 1)
    lhs = (jac.T @ jac + sp.diags(diag)).tocsc()
    rhs_vec = jac.T @ np.concatenate(rhs)
    x = np.zeros((m, 6))
    x[1:] = np.asarray(spsolve(lhs, rhs_vec), np.float64).reshape(m - 1, 6)
    residual = []
    for _, a, b, jk, jf in spans:
        da = _points(_correction_matrix(x[jk], origin[jk], scale), a)
        db = _points(_correction_matrix(x[jf], origin[jf], scale), b)
        residual.append(float(np.mean(np.linalg.norm(da - db, axis=1))))
    return x, np.array(residual)
