from __future__ import annotations

from pathlib import Path

import numpy as np

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.mot import read_detections, read_sequence_info
from tracker import AgriSORT, TrackerConfig


def test_render_is_deterministic(tmp_path: Path) -> None:
    spec = DemoSpec(frames=8, width=320, height=180, bunches=5)
    a = render_demo(tmp_path / "a", spec)
    b = render_demo(tmp_path / "b", spec)
    for rel in ("gt/gt.txt", "det/det.txt", "camera/homographies.txt", "img1/000008.jpg"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes()
    info = read_sequence_info(a)
    assert (info.length, info.width, info.height) == (8, 320, 180)


def test_u_turn_keeps_ids_with_world_memory(demo_seq: Path) -> None:
    """The demo camera walks out and back: with the true motion, a bunch seen twice keeps one ID."""
    info = read_sequence_info(demo_seq)
    dets = read_detections(demo_seq / "det" / "det.txt")
    truth = np.loadtxt(demo_seq / "camera" / "homographies.txt", delimiter=",")[:, 1:].reshape(-1, 3, 3)
    gt = np.loadtxt(demo_seq / "gt" / "gt.txt", delimiter=",")
    counts = {}
    for preset in ("default", "paper"):
        tracker = AgriSORT(TrackerConfig.preset(preset, fps=info.frame_rate, cmc="none"))
        for k in range(1, info.length + 1):
            d = dets.get(k)
            boxes = d.boxes if d else np.zeros((0, 4))
            scores = d.scores if d else np.zeros(0)
            tracker.update(boxes, scores, motion=truth[k - 1], image_size=(info.width, info.height))
        counts[preset] = tracker.track_count
    n_gt = len(np.unique(gt[:, 1]))
    assert abs(counts["default"] - n_gt) <= 1
    assert counts["paper"] > counts["default"]  # without memory, bunches seen again get new IDs
