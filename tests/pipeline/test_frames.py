"""``read_frames``, the front door for Python: frames in order with their detections and decoded images."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from recordings import LEFT, RIGHT, RIGHT_OFFSET_NS, two_camera_recording

import agrisort_logs
from agrisort_logs import AgriSORT, TrackerConfig, process_recording, read_frames
from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.errors import TopicError, UsageError
from agrisort_logs.pipeline import ProcessOptions
from converters.recording import sequence_to_recording

README = Path(__file__).resolve().parents[2] / "README.md"
DEMO_RECORDING = "out/demo/recordings/demo_row.mcap"


@pytest.fixture(scope="module")
def recording(demo_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test row as a ROS 2 MCAP, its detections logged 20 ms after each image (as a robot logs them)."""
    out = tmp_path_factory.mktemp("frames") / "row.mcap"
    return sequence_to_recording(demo_seq, out, detections_latency_ns=20_000_000).path


def _det_txt(seq: Path) -> dict[int, np.ndarray]:
    rows = np.loadtxt(seq / "det" / "det.txt", delimiter=",", ndmin=2)
    return {int(f) - 1: rows[rows[:, 0] == f] for f in np.unique(rows[:, 0])}


def test_the_entry_points_are_exported() -> None:
    for name in ("AgriSORT", "TrackerConfig", "process_recording", "open_recording", "read_frames"):
        assert name in agrisort_logs.__all__ and callable(getattr(agrisort_logs, name))
    with pytest.raises(AttributeError):
        _ = agrisort_logs.no_such_entry_point  # type: ignore[attr-defined]


def test_frames_come_in_order_with_their_own_detections(recording: Path, demo_seq: Path) -> None:
    expected = _det_txt(demo_seq)
    images = sorted((demo_seq / "img1").iterdir())
    frames = list(read_frames(recording))
    assert [f.index for f in frames] == list(range(len(images)))
    assert all(f.topic == "/camera/color/image_raw/compressed" for f in frames)
    assert all(a.stamp_ns < b.stamp_ns for a, b in itertools.pairwise(frames))
    first = frames[0].image
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3  # BGR at full size
    for frame in frames:
        want = expected.get(frame.index, np.zeros((0, 7)))
        assert len(frame.boxes) == len(want), frame.index
        xywh = np.column_stack([frame.boxes[:, :2], frame.boxes[:, 2:] - frame.boxes[:, :2]])
        np.testing.assert_allclose(np.sort(xywh, axis=0), np.sort(want[:, 2:6], axis=0), atol=0.01)
        np.testing.assert_allclose(np.sort(frame.scores), np.sort(want[:, 6]), atol=1e-6)


def test_tracking_its_frames_gives_the_tracks_of_process(recording: Path, tmp_path: Path) -> None:
    tracker = AgriSORT(TrackerConfig.preset("default"))
    n = detections = 0
    for frame in read_frames(recording, grey=True):
        assert frame.image.ndim == 2
        tracker.update(frame.boxes, frame.scores, frame.image, timestamp=frame.stamp_ns * 1e-9)
        n += 1
        detections += len(frame.scores)
    summary = process_recording(recording, tmp_path / "out", ProcessOptions(fast_decode=False))
    (cam,) = summary.cameras
    assert n == cam.frames_decoded > 0
    assert detections == cam.detections > 0
    assert tracker.track_count == cam.tracks_before_stitching > 0


def test_images_alone_and_the_errors(recording: Path) -> None:
    frames = list(read_frames(recording, "/camera/color/image_raw/compressed", detections=False))
    assert len(frames) > 0 and all(len(f.boxes) == 0 for f in frames)
    with pytest.raises(TopicError, match="/no/such/topic"):
        next(read_frames(recording, "/no/such/topic"))
    with pytest.raises(TopicError, match="/no/detections"):
        next(read_frames(recording, detections_topics="/no/detections"))
    with pytest.raises(UsageError):
        next(read_frames(recording, detections_topics={"/not/a/camera": "/camera/detections"}))


def _readme_python_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## From Python\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```python\n(.*?)^```", section, flags=re.MULTILINE | re.DOTALL)
    assert len(blocks) == 1, "README: one python block under From Python"
    return str(blocks[0])


def test_the_readme_example_runs_on_a_recording(recording: Path, tmp_path: Path) -> None:
    code = _readme_python_example()
    assert DEMO_RECORDING in code and len(code.strip().splitlines()) <= 12  # about ten lines
    run = subprocess.run(
        [sys.executable, "-c", code.replace(DEMO_RECORDING, str(recording))],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    lines = run.stdout.splitlines()
    assert lines[0].startswith("0 (360, 640, 3) ")  # frame 0, its BGR image, its detections
    counted = re.fullmatch(r"(\d+) bunches in (.*)", lines[-1])
    assert counted is not None and int(counted.group(1)) > 0, lines[-1]
    assert (tmp_path / counted.group(2)).is_file()


def test_two_cameras_each_get_the_detections_of_their_own_namespace(
    demo_seq: Path, tmp_path: Path
) -> None:
    other = render_demo(tmp_path / "other", DemoSpec(frames=60, width=640, height=360, bunches=20, seed=11))
    rec = two_camera_recording(tmp_path / "two.mcap", demo_seq, other)
    expected = {LEFT: _det_txt(demo_seq), RIGHT: _det_txt(other)}
    assert len(expected[LEFT][0]) != len(expected[RIGHT][0])  # the two rows differ from the first frame
    frames = list(read_frames(rec, [LEFT, RIGHT], grey=True))
    by_topic = {t: [f for f in frames if f.topic == t] for t in (LEFT, RIGHT)}
    n = len(sorted((demo_seq / "img1").iterdir()))
    for topic, got in by_topic.items():
        assert [f.index for f in got] == list(range(n)), topic
        for f in got:
            want = expected[topic].get(f.index, np.zeros((0, 7)))
            np.testing.assert_allclose(np.sort(f.scores), np.sort(want[:, 6]), atol=1e-6)
    assert {f.topic for f in frames[: n // 2]} == {LEFT, RIGHT}  # interleaved as they settle, not one by one
    offsets = [f.stamp_ns - g.stamp_ns for f, g in zip(by_topic[RIGHT], by_topic[LEFT], strict=True)]
    assert offsets == [RIGHT_OFFSET_NS] * n
