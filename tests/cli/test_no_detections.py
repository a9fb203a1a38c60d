"""``process`` on a recording without detections says how to get them: a model first."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.cli import main
from converters.recording import Frame, write_frames_recording


def _frames() -> Iterator[Frame]:
    for k in range(3):
        yield k, np.full((48, 64, 3), 40 * k, np.uint8), np.zeros((0, 4)), np.zeros(0)


def test_no_detection_source_suggests_a_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_frames_recording(_frames(), tmp_path / "photos.mcap", fps=15, detections_topic=None).path
    assert main(["process", str(rec), "--out", str(tmp_path / "out"), "--no-progress"]) == 1
    (line,) = [x for x in capsys.readouterr().err.splitlines() if x.startswith("agrisort-logs: error:")]
    assert str(rec) in line and "no Detection2DArray topic" in line
    assert "--model best.onnx" in line and "--detections det.txt" in line
    assert not (tmp_path / "out" / "photos").exists()
