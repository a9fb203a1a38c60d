"""process --model: a detector run on every frame in batches, its boxes tracked, saved and counted."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from agrisort_logs.cli import main
from converters.recording import sequence_to_recording

torch = pytest.importorskip("torch")

# two candidates in a 640x640 input (YOLOv8 layout, one class): centre x, centre y, w, h, score
CANDIDATES = np.array([[320, 320, 100, 60, 0.9], [100, 300, 40, 50, 0.6]], np.float32)


class Fixed(torch.nn.Module):  # type: ignore[misc]
    """Outputs CANDIDATES (plus zero-score anchors) for every frame of any batch, in (B, 5, N)."""

    def __init__(self) -> None:
        super().__init__()
        table = np.zeros((5, 16), np.float32)
        table[:, : len(CANDIDATES)] = CANDIDATES.T
        self.register_buffer("table", torch.from_numpy(table))

    def forward(self, x: Any) -> Any:
        return x[:, :1, :5, :16].reshape(x.shape[0], 5, 16) * 0 + self.table


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "fixed.torchscript"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is what the exporters still write
        traced = torch.jit.trace(Fixed().eval(), torch.zeros(2, 3, 640, 640))
    traced.save(str(path))
    return path


@pytest.fixture(scope="module")
def recording(demo_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sequence_to_recording(demo_seq, tmp_path_factory.mktemp("rec") / "walk.mcap").path


def _expected_boxes(width: int, height: int) -> list[list[float]]:
    """The candidates mapped back to a width x height frame through the letterbox (xywh, full pixels)."""
    r = min(640 / height, 640 / width)
    left, top = round((640 - round(width * r)) / 2 - 0.1), round((640 - round(height * r)) / 2 - 0.1)
    out = []
    for cx, cy, w, h, _ in CANDIDATES:
        x1, y1 = (cx - w / 2 - left) / r, (cy - h / 2 - top) / r
        out.append([x1, y1, w / r, h / r])
    return out


def _topic_counts(path: Path) -> dict[str, int]:
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    by_id = summary.statistics.channel_message_counts
    return {c.topic: by_id.get(i, 0) for i, c in summary.channels.items()}


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.slow
def test_the_model_detects_every_frame(model: Path, recording: Path, tmp_path: Path, batch: int) -> None:
    out = tmp_path / "out"
    args = ["process", str(recording), "--out", str(out), "--model", str(model), "--batch", str(batch)]
    assert main([*args, "--save-detections", "--no-progress"]) == 0
    folder = out / "walk"
    s = json.loads((folder / "summary.json").read_text())
    cam = s["cameras"][0]
    assert cam["detections_source"].startswith("model fixed.torchscript")
    assert s["detector"]["format"] == "torchscript" and s["detector"]["layout"].startswith("yolov8")
    dets = pq.read_table(folder / "detections.parquet").to_pandas()
    frames = cam["frames_decoded"]
    assert len(dets) == 2 * frames and sorted(dets.frame_index.unique()) == list(range(frames))
    want = _expected_boxes(cam["width"], cam["height"])
    for _, d in dets.groupby("frame_index"):
        got = d.sort_values("score", ascending=False)[["x", "y", "w", "h"]].to_numpy()
        np.testing.assert_allclose(got, want, atol=0.05)
    counts = _topic_counts(folder / "annotated.mcap")
    topic = cam["image_topic"]
    assert counts[f"{topic}/agrisort/detections"] == frames  # the model's, saved
    assert counts["/camera/detections"] == _topic_counts(recording)["/camera/detections"]  # copied as it was
    assert pq.read_table(folder / "tracks.parquet").num_rows > 0


@pytest.mark.slow
def test_batches_give_the_same_tables(model: Path, recording: Path, tmp_path: Path) -> None:
    tables = []
    for batch in ("1", "4"):
        out = tmp_path / batch
        assert (
            main(["process", str(recording), "--out", str(out), "--model", str(model), "--batch", batch]) == 0
        )
        tables.append(pq.read_table(out / "walk" / "tracks.parquet").to_pydict())
    assert tables[0] == tables[1]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        pytest.param(["--model", "nope.onnx"], "--model nope.onnx: no such file", id="missing-file"),
        pytest.param(["--save-detections"], "--save-detections needs --model", id="save-without-model"),
        pytest.param(["--model", "{model}", "--detections-topic", "/x"], "leave out", id="model-and-topic"),
        pytest.param(["--model", "{model}", "--device", "tpu"], "--device", id="bad-device"),
        pytest.param(["--model", "{model}", "--conf", "1.5"], "--conf", id="bad-conf"),
    ],
)
def test_usage_errors(
    model: Path,
    recording: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    args = [a.replace("{model}", str(model)) for a in extra]
    assert main(["process", str(recording), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "walk").exists()
