"""motion.parquet: every tracked frame's camera motion, kept for the counting stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from agrisort_logs.pipeline.process import process_recording
from agrisort_logs.write.tables import MOTION_TERMS
from converters.recording import sequence_to_recording


@pytest.mark.slow
def test_motion_table_matches_the_true_camera_motion(demo_seq: Path, tmp_path: Path) -> None:
    rec = sequence_to_recording(demo_seq, tmp_path / "row.mcap")
    summary = process_recording(rec.path, tmp_path / "out")
    motion = pq.read_table(summary.outputs["motion"]).to_pydict()
    tracks = pq.read_table(summary.outputs["tracks"]).to_pydict()
    cam = summary.cameras[0]
    n = cam.frames_decoded
    assert motion["frame_index"] == list(range(n))
    assert set(tracks["frame_index"]) <= set(motion["frame_index"])
    assert set(motion["image_topic"]) == {cam.image_topic} and set(motion["recording"]) == {"row"}
    assert motion["source"][0] == "fallback-identity" and motion["ok"][0] is False  # the first frame
    assert set(motion["source"][1:]) <= {"estimate", "fallback-last"}
    assert sum(not ok for ok in motion["ok"][1:]) == cam.motion_failures
    estimated = np.stack([np.array(motion[t]) for t in MOTION_TERMS], axis=1).reshape(-1, 3, 3)
    truth = np.loadtxt(demo_seq / "camera" / "homographies.txt", delimiter=",")[:, 1:].reshape(-1, 3, 3)
    assert estimated.shape == truth.shape
    np.testing.assert_allclose(estimated[:, 2], np.tile([0.0, 0.0, 1.0], (n, 1)), atol=1e-9)  # affine
    xs, ys = np.meshgrid(np.linspace(0, rec.width, 9), np.linspace(0, rec.height, 5))
    pts = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    ok = np.array(motion["ok"])
    err = [
        np.median(np.linalg.norm((e @ pts)[:2] / (e @ pts)[2] - (t @ pts)[:2] / (t @ pts)[2], axis=0))
        for e, t in zip(estimated[ok], truth[ok], strict=True)
    ]
    assert ok.sum() >= 0.9 * n
    assert np.median(err) < 1.5  # full-resolution pixels, as the boxes are
    assert summary.outputs["motion"].endswith("motion.parquet")
