"""Per-group reductions over boxes sorted by group (one group: one track of one camera), with numpy.

:func:`agrisort_logs.count.bunches.build_bunches` reduces every matched box of a recording to its bunch
with these: each is a few arrays the size of the boxes, never a Python object per box.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["distinct_per_group", "group_best", "group_median", "spanned_rows"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def group_median(g: IntArray, values: FloatArray, n: int) -> FloatArray:
    """The median of each group's non-NaN values (NaN for a group without any)."""
    out = np.full(n, np.nan)
    ok = ~np.isnan(values)
    gv, vv = g[ok], values[ok]
    order = np.lexsort((vv, gv))
    gv, vv = gv[order], vv[order]
    counts = np.bincount(gv, minlength=n)
    starts = np.cumsum(counts) - counts
    has = counts > 0
    lo = starts[has] + (counts[has] - 1) // 2
    hi = starts[has] + counts[has] // 2
    out[has] = (vv[lo] + vv[hi]) / 2
    return out


def group_best(g: IntArray, score: FloatArray, n: int, eligible: NDArray[np.bool_]) -> IntArray:
    """Each group's first eligible index of highest score (rows sorted by time in a group); -1 for none."""
    s = np.where(eligible & ~np.isnan(score), score, -np.inf)
    top = np.full(n, -np.inf)
    np.maximum.at(top, g, s)
    hit = np.flatnonzero(eligible & (s == top[g]))
    out = np.full(n, -1, dtype=np.int64)
    groups, first = np.unique(g[hit], return_index=True)
    out[groups] = hit[first]
    return out


def distinct_per_group(g: IntArray, values: IntArray, n: int) -> IntArray:
    """How many distinct ``values`` each of the ``n`` groups has.

    One int64 key a box is sorted, not (group, value) pairs as rows: a fraction of the memory on an
    hour's boxes.
    """
    if not len(values):
        return np.zeros(n, np.int64)
    low = int(values.min())
    span = int(values.max()) - low + 1
    if n * span >= 2**62:  # the keys would overflow: pairs as rows
        return np.bincount(np.unique(np.stack([g, values]), axis=1)[0], minlength=n)
    keys = np.unique(g * span + (values - low))
    return np.bincount(keys // span, minlength=n)


def spanned_rows(g: IntArray, rows: IntArray, names: list[str], n: int) -> list[list[str]]:
    """Each group's distinct rows, in the order its boxes (sorted by time in a group) first have them."""
    out: list[list[str]] = [[] for _ in range(n)]
    have = np.flatnonzero(rows >= 0)
    if not len(have):
        return out
    key = g[have] * (len(names) + 1) + rows[have]
    _, first = np.unique(key, return_index=True)
    firsts = have[np.sort(first)]  # each (group, row)'s first box, in box order
    for group, code in zip(g[firsts].tolist(), rows[firsts].tolist(), strict=True):
        out[group].append(names[code])
    return out
