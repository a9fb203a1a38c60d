"""What a batch worker runs a recording with: one core per recording, the user's other options as given."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from agrisort_logs.batch import TaskSpec
from agrisort_logs.batch.fingerprint import Fingerprint
from agrisort_logs.detect import ModelOptions
from agrisort_logs.pipeline.process import ProcessOptions
from tracker import TrackerConfig


def _spec(options: ProcessOptions, tmp_path: Path, **kw: int) -> TaskSpec:
    return TaskSpec(tmp_path / "r.mcap", tmp_path / "out", "r", "", options, Fingerprint("i", "s"), **kw)


def test_a_tracking_task_decodes_on_the_workers_own_thread(tmp_path: Path) -> None:
    given = ProcessOptions(decode_workers=3, config=TrackerConfig.preset("paper"), max_pending=9)
    run = _spec(given, tmp_path).worker_options()
    assert run.decode_workers == 0
    assert replace(run, decode_workers=3) == given  # nothing else changes
    assert _spec(given, tmp_path, decode_workers=2).worker_options().decode_workers == 2


def test_a_task_with_a_model_keeps_its_decoding_threads(tmp_path: Path) -> None:
    given = ProcessOptions(decode_workers=3, model=ModelOptions(tmp_path / "m.onnx"))
    assert _spec(given, tmp_path).worker_options() == given
