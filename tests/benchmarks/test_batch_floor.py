"""benchmarks/batch.py's floor peers: they read every image of a real recording, and only its images."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from recordings import convert

from benchmarks import batch


@pytest.fixture(scope="module")
def bb():
    return batch  # imported by its package name, so that spawned worker processes can import it too


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2-db3"])
@pytest.mark.parametrize("motion", [False, True], ids=["decode", "motion"])
@pytest.mark.slow
def test_a_floor_task_decodes_each_frame_once_and_skips_the_detections(
    bb, demo_seq: Path, tmp_path: Path, fmt: str, motion: bool
) -> None:
    rec = convert(demo_seq, tmp_path, fmt, "jpeg").path  # with a Detection2DArray topic beside the images
    out = bb._floor_task(str(rec), motion)
    assert out["frames"] == 60
    assert out["cpu_s"] > 0 and out["task_s"] > 0 and out["peak_rss_mb"] > 0


@pytest.mark.slow
def test_the_floor_cases_are_in_the_table_each_over_its_own_one_worker(
    bb, demo_seq: Path, tmp_path: Path
) -> None:
    rec = convert(demo_seq, tmp_path, "mcap", "jpeg").path
    one = bb._floor_case("floor-decode", 1, [rec, rec])
    assert (one["frames"], one["recordings"], one["workers"]) == (120, 2, 1)
    assert one["frames_per_s_per_core"] == pytest.approx(one["frames"] / one["wall_s"])
    assert bb._overhead(one) == "-"
    assert json.loads(json.dumps(one, allow_nan=False))["overhead_s_mean"] is None  # --json stays valid JSON
