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

_GRID = np.array([[u, v] for v in (0.0, 0.5, 1.0) for u in (0.0, 0.5, 1.0)])  # of the unit square


@dataclass(frozen=True)
class Alignment:
    """What the global alignment did.

    Attributes:
        poses: Every frame's aligned 3x3 transform, its pixels -> the row frame.
        used: Closures honoured by the solution.
        dropped: Closures dropped because the solution could not honour them (their indices).
        residual_px: Each used closure's mean residual after the solve, in row-frame pixels.
        seconds: Time the solve took.
    """

    poses: list[FloatArray]
    used: int
    dropped: list[int]
    residual_px: list[float]
    seconds: float


def _points(pose: FloatArray, pts: FloatArray) -> FloatArray:
    p = pts @ pose[:2, :2].T + pose[:2, 2]
    w = pts @ pose[2, :2] + pose[2, 2]
    out: FloatArray = p / np.where(np.abs(w) < 1e-12, 1e-12, w)[:, None]
    return out


def _design(q: FloatArray, origin: FloatArray, scale: float) -> FloatArray:
    """(2n, 6) rows of D(q) - q in the node's six unknowns [a, b, tx, c, d, ty] for points q (n, 2)."""
    u = (q - origin) / scale
    rows = np.zeros((2 * len(q), 6))
    rows[0::2, 0], rows[0::2, 1], rows[0::2, 2] = u[:, 0], u[:, 1], 1.0
    rows[1::2, 3], rows[1::2, 4], rows[1::2, 5] = u[:, 0], u[:, 1], 1.0
    return rows


def align_poses(
    poses: Sequence[FloatArray],
    closures: Sequence[Closure],
    image_sizes: Sequence[tuple[float, float]],
    closure_weight: float = 1.0,
    max_residual_px: float = 8.0,
    max_nodes: int = 5000,
    linear_prior: float = 0.1,
) -> Alignment:
    """Align a walk's chained poses with its loop closures.

    Args:
        poses: Every frame's chained 3x3 transform, its pixels -> the row frame (frame 0: the identity).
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
    chained = [np.asarray(p, np.float64) for p in poses]
    if n < 2 or not closures:
        return Alignment(chained, 0, [], [], time.perf_counter() - t0)
    sizes = np.array(
        [(w, h) if np.isfinite(w) and np.isfinite(h) else (1280.0, 720.0) for w, h in image_sizes], float
    ).reshape(-1, 2)
    stride = max(1, int(np.ceil(n / max_nodes)))
    nodes = np.arange(0, n, stride)
    if nodes[-1] != n - 1:
        nodes = np.append(nodes, n - 1)
    node_of = np.minimum(np.searchsorted(nodes, np.arange(n), side="right") - 1, len(nodes) - 1)
    scale = float(np.median(sizes[:, 0]))
    grid = [_GRID * sizes[i] for i in range(n)]
    origin = np.array([_points(chained[i], grid[i][4:5])[0] for i in nodes])  # node centres in the row
    active = list(range(len(closures)))
    dropped: list[int] = []
    while True:
        corr, residual = _solve(
            chained, closures, active, nodes, origin, grid, scale, closure_weight, linear_prior
        )
        worst = int(np.argmax(residual)) if len(residual) else -1
        limit = max(max_residual_px, 3.0 * float(np.median(residual))) if len(residual) else 0.0
        if worst < 0 or residual[worst] <= limit or len(active) == 1:
            if worst >= 0 and residual[worst] > limit:  # the only closure left is not honoured either
                dropped.append(active.pop())
                corr, residual = np.zeros((len(nodes), 6)), np.zeros(0)
            break
        dropped.append(active.pop(worst))
    mats = [_correction_matrix(corr[j], origin[j], scale) for j in range(len(nodes))]
    aligned = []
    for i in range(n):
        j = int(node_of[i])
        if nodes[j] == i or j + 1 >= len(nodes):
            d = mats[j]
        else:  # between two nodes: the corrections interpolated
            a = (i - nodes[j]) / (nodes[j + 1] - nodes[j])
            d = (1 - a) * mats[j] + a * mats[j + 1]
        aligned.append(d @ chained[i])
    return Alignment(aligned, len(active), sorted(dropped), residual.tolist(), time.perf_counter() - t0)


def _correction_matrix(c: FloatArray, origin: FloatArray, scale: float) -> FloatArray:
    """The 3x3 D with D(q) = q + A (q - origin) / scale + t for unknowns c = [a, b, tx, c, d, ty]."""
    a = np.array([[c[0], c[1]], [c[3], c[4]]]) / scale
    d = np.eye(3)
    d[:2, :2] += a
    d[:2, 2] = np.array([c[2], c[5]]) - a @ origin
    return d


def _solve(
    chained: list[FloatArray],
    closures: Sequence[Closure],
    active: list[int],
    nodes: NDArray[np.int64],
    origin: FloatArray,
    grid: list[FloatArray],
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
    # frames between them, as the chain's error grows with them)
    for j in range(1, m):
        q = _points(chained[nodes[j]], grid[nodes[j]])
        w = 1.0 / np.sqrt(nodes[j] - nodes[j - 1])
        add(_design(q, origin[j - 1], scale), j - 1, count, 1.0, w)
        add(_design(q, origin[j], scale), j, count, -1.0, w)
        rhs.append(np.zeros(2 * len(q)))
        count += 2 * len(q)
    spans = []
    node_of = np.searchsorted(nodes, np.arange(len(chained)), side="right") - 1
    for i in active:
        cl = closures[i]
        g = grid[cl.frame]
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
