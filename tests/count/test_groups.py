"""Per-group reductions of the counting stage, against the plain Python answer."""

from __future__ import annotations

import numpy as np
import pytest

from agrisort_logs.count.groups import distinct_per_group

CASES = {
    "one-group-one-value": ([0, 0, 0], [5, 5, 5], 1),
    "repeats-not-adjacent": ([0, 0, 0, 0, 1, 1], [3, 4, 3, 4, 3, 3], 2),
    "negative-values": ([0, 1, 1, 2], [-7, -7, 2, -1], 3),
    "a-group-without-boxes": ([0, 0, 2], [1, 2, 1], 3),
    "keys-would-overflow": ([0, 1, 1, 1], [0, 2**61, 0, 2**61], 4),
    "no-boxes": ([], [], 2),
}


@pytest.mark.parametrize("groups, values, n", CASES.values(), ids=CASES.keys())
def test_distinct_values_per_group(groups: list[int], values: list[int], n: int) -> None:
    g, v = np.array(groups, np.int64), np.array(values, np.int64)
    expected = [len({b for a, b in zip(groups, values, strict=True) if a == k}) for k in range(n)]
    assert distinct_per_group(g, v, n).tolist() == expected


def test_distinct_values_on_many_random_boxes() -> None:
    rng = np.random.default_rng(0)
    g = np.sort(rng.integers(0, 500, 20000))
    v = rng.integers(0, 3000, 20000)
    pairs = np.unique(np.stack([g, v]), axis=1)[0]
    assert np.array_equal(distinct_per_group(g, v, 500), np.bincount(pairs, minlength=500))
