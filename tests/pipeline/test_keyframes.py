"""Loop closing's keyframes in a spool file: written, read back, forgotten and removed from ``tmp_path``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from loopwalk import SEEN, SPACING, count_walk, walk_out_and_back

from agrisort_logs.pipeline.keyframes import SpooledKeyframes
from tracker import KeyframeData, TrackerConfig


def _data(seed: int, n: int = 50, thumb: int = 700) -> KeyframeData:
    rng = np.random.default_rng(seed)
    return KeyframeData(
        rng.uniform(0, 1280, (n, 2)).astype(np.float32),
        rng.integers(0, 256, (n, 32), dtype=np.uint8),
        rng.integers(0, 256, thumb, dtype=np.uint8),
    )


@pytest.mark.parametrize(
    ("name", "sizes"),
    [
        ("one keyframe", [(50, 700)]),
        ("keyframes of different sizes", [(50, 700), (300, 12000), (7, 0), (120, 3)]),
        ("a keyframe without features or thumbnail", [(0, 0), (40, 10)]),
    ],
)
def test_what_is_put_is_read_back(tmp_path: Path, name: str, sizes: list[tuple[int, int]]) -> None:
    store = SpooledKeyframes(tmp_path / "k.spool")
    kept = [_data(i, n, t) for i, (n, t) in enumerate(sizes)]
    handles = [store.put(d) for d in kept]
    assert len(set(handles)) == len(handles), name
    for h, d in reversed(list(zip(handles, kept, strict=True))):  # in any order
        back = store.get(h)
        for a, b in ((back.points, d.points), (back.descriptors, d.descriptors), (back.thumb, d.thumb)):
            assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert store.nbytes == 0 and store.file_bytes == sum(d.nbytes for d in kept)
    assert (tmp_path / "k.spool").stat().st_size == store.file_bytes


def test_forgotten_keyframes_are_gone_and_the_file_goes_at_close(tmp_path: Path) -> None:
    path = tmp_path / "k.spool"
    store = SpooledKeyframes(path)
    a, b = store.put(_data(1)), store.put(_data(2))
    store.discard(a)
    with pytest.raises(KeyError):
        store.get(a)
    assert np.array_equal(store.get(b).thumb, _data(2).thumb)
    store.clear()
    assert path.stat().st_size == 0 and store.file_bytes == 0
    c = store.put(_data(3))
    assert c not in (a, b) and np.array_equal(store.get(c).points, _data(3).points)
    store.close()
    assert not path.exists()
    with pytest.raises(ValueError, match="closed"):
        store.put(_data(4))


def test_a_walk_with_its_keyframes_in_a_file_closes_the_same_loops(tmp_path: Path) -> None:
    config = TrackerConfig.preset("default", fps=15.0)
    mine, motions, _ = walk_out_and_back(config, drift_px=SPACING)
    store = SpooledKeyframes(tmp_path / "k.spool")
    other, _, matched = walk_out_and_back(config, drift_px=SPACING, store=store)
    assert other.loops is not None and other.loops.stats.accepted >= 1
    assert store.file_bytes > 20 * 1000 * other.loops.stats.keyframes // 2  # the images went to the file
    assert [(c.keyframe, c.frame) for c in other.closures] == [(c.keyframe, c.frame) for c in mine.closures]
    for x, y in zip(other.closures, mine.closures, strict=True):
        assert np.array_equal(x.matrix, y.matrix)
    assert count_walk(other, motions, matched, align=True) == SEEN
    store.close()
