"""batch --model: the detector runs in each worker; the model file is part of the fingerprint."""

from __future__ import annotations

import contextlib
import io
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from batch.kit import batch_json, recording_of, run_cli, statuses

from agrisort_logs.batch import BatchItem, BatchOptions
from agrisort_logs.batch.run import plan_batch
from agrisort_logs.detect import ModelOptions
from agrisort_logs.pipeline.process import ProcessOptions

pytestmark = pytest.mark.slow  # a batch whose workers run a model

torch = pytest.importorskip("torch")

CANDIDATES = np.array([[320, 320, 100, 60, 0.9], [100, 300, 40, 50, 0.6]], np.float32)


class Fixed(torch.nn.Module):  # type: ignore[misc]
    """Two candidates (YOLOv8 layout, one class) for every frame, scaled by ``k``."""

    def __init__(self, k: float) -> None:
        super().__init__()
        table = np.zeros((5, 16), np.float32)
        table[:, : len(CANDIDATES)] = CANDIDATES.T * np.array([[k], [k], [1], [1], [1]], np.float32)
        self.register_buffer("table", torch.from_numpy(table))

    def forward(self, x: Any) -> Any:
        return x[:, :1, :5, :16].reshape(x.shape[0], 5, 16) * 0 + self.table


def _save(path: Path, k: float) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.trace(Fixed(k).eval(), torch.zeros(2, 3, 640, 640)).save(str(path))
    return path


def test_the_workers_run_the_model_and_a_new_model_redoes_the_recordings(recs: Path, tmp_path: Path) -> None:
    model = _save(tmp_path / "fixed.torchscript", 1.0)
    out = tmp_path / "out"
    argv = ["batch", str(recording_of(recs, "c")), "--out", str(out), "--model", str(model), "--no-progress"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert run_cli([*argv, "--workers", "1"]) == 0
        summary = json.loads((out / "c" / "summary.json").read_text())
        assert summary["cameras"][0]["detections_source"].startswith("model fixed.torchscript")
        assert run_cli(argv) == 0
        assert statuses(out) == {"c": "skipped"}
        _save(model, 0.9)  # another model in the same file
        assert run_cli(argv) == 0
    entry = batch_json(out)["recordings"][0]
    assert (
        entry["status"] == "done" and entry["redo_reason"] == "the settings or the software version changed"
    )


@pytest.mark.parametrize(("device", "gpus"), [("cpu", 0.0), ("cuda", 1.0), ("cuda:1", 1.0)])
def test_a_model_on_a_gpu_asks_each_task_for_one(
    recs: Path, tmp_path: Path, device: str, gpus: float
) -> None:
    model = ModelOptions(path=tmp_path / "m.onnx", device=device)
    plan = plan_batch(
        [BatchItem(recs / "a.mcap")], ProcessOptions(model=model), BatchOptions(tmp_path / "out")
    )
    assert plan.specs[0].num_gpus == gpus
    plan = plan_batch([BatchItem(recs / "a.mcap")], ProcessOptions(), BatchOptions(tmp_path, num_gpus=0.5))
    assert plan.specs[0].num_gpus == 0.5
