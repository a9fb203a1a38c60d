"""benchmarks/variants.py: variants parsed by option type; forward passes cached by what they depend on."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_modules import load_benchmark

from agrisort_logs.mot import read_sequence_info
from agrisort_logs.pipeline.sequence import track_sequence
from tracker import TrackerConfig


@pytest.fixture(scope="module")
def vm():
    return load_benchmark("variants")


GOOD: dict[str, tuple[str, dict[str, Any]]] = {
    "a float": ("d:stitch_distance=0.8", {"stitch_distance": 0.8}),
    "an int and a bool": ("m:min_hits=3,world_memory=false", {"min_hits": 3, "world_memory": False}),
    "a string": ("orb:cmc=orb-affine", {"cmc": "orb-affine"}),
}

BAD = {
    "no name": "stitch_distance=0.8",
    "no options": "name:",
    "an unknown option": "x:stitch_distanse=0.8",
    "a value of the wrong type": "x:min_hits=two",
    "a bool that is not one": "x:backfill=maybe",
    "a value the tracker refuses": "x:iou_threshold=1.5",
}


@pytest.mark.parametrize("case", GOOD)
def test_a_variant_is_parsed_with_each_options_type(vm, case: str) -> None:
    text, expected = GOOD[case]
    name, overrides = vm.parse_variant(text)
    assert name == text.split(":")[0] and overrides == expected
    assert all(type(v) is type(expected[k]) for k, v in overrides.items())


@pytest.mark.parametrize("case", BAD)
def test_a_bad_variant_is_refused(vm, case: str) -> None:
    from tracker import ConfigError

    with pytest.raises((ValueError, ConfigError)):
        vm.parse_variant(BAD[case])


def test_stitching_options_share_a_forward_pass_and_the_others_do_not(vm) -> None:
    base = TrackerConfig.preset("default")
    key = vm.forward_key(base)
    assert vm.forward_key(replace(base, stitch_distance=0.5, stitch_size_ratio=3.0)) == key
    assert vm.forward_key(replace(base, offline_stitch=False, fps=10.0)) == key
    assert vm.forward_key(replace(base, min_hits=3)) != key
    assert vm.forward_key(replace(base, iou_threshold=0.3)) != key  # stitching reads it, and so does tracking


@pytest.mark.slow
def test_the_cached_forward_pass_is_reused_and_counts_as_the_tracker_does(
    vm, demo_seq: Path, tmp_path: Path
) -> None:
    info = read_sequence_info(demo_seq)
    config = TrackerConfig.preset("default")
    rows, motions, closures = vm.forward(info, config, tmp_path)
    (cached,) = (tmp_path / vm.forward_key(config)).glob("*.npz")
    stamp = cached.stat().st_mtime_ns
    again = vm.forward(info, replace(config, stitch_distance=0.5), tmp_path)
    assert cached.stat().st_mtime_ns == stamp and list(tmp_path.iterdir()) == [cached.parent]
    assert np.array_equal(again[0], rows) and np.array_equal(again[1], motions)
    assert closures and [(c.keyframe, c.frame, c.inliers) for c in again[2]] == [
        (c.keyframe, c.frame, c.inliers) for c in closures
    ]
    assert all(np.array_equal(a.matrix, b.matrix) for a, b in zip(again[2], closures, strict=True))
    assert motions.shape == (info.length, 3, 3) and rows.shape[1] == 7
    # stitched from the cache, the count is the one of a whole run of the tracker with its offline pass
    got = vm.explain(info, config, tmp_path)
    run = track_sequence(info, None, config)
    whole = np.array([r[:6] for r in run.rows], dtype=np.float64)
    want = vm.breakdown(info.name, vm.read_rows(demo_seq / "gt" / "gt.txt", gt=True), whole)
    assert (got.track_ids, got.splits, got.false_tracks, got.missed) == (
        want.track_ids,
        want.splits,
        want.false_tracks,
        want.missed,
    )
    assert got.track_ids == run.tracks
    assert vm.cell([got]) == f"{abs(got.count_error)} / {got.splits + got.false_tracks + got.missed}"
