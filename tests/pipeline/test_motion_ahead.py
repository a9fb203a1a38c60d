"""``process`` with decoding workers estimates each camera's motion ahead, on a thread of its own.

The outputs must be those of the run that estimates on the main thread (``decode_workers=0``): every
table, the annotated recording's messages, the count. Real recordings written to ``tmp_path``.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from recordings import LEFT, RIGHT, convert, messages_of, render, two_camera_recording

from agrisort_logs.pipeline.process import ProcessOptions, process_recording

TABLES = ("tracks", "detections", "motion", "bunches", "yield")


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from dataclasses import replace

    from recordings import SPEC

    root = tmp_path_factory.mktemp("ahead")
    seq = render(root / "a")
    seq2 = render(root / "b", replace(SPEC, name="Row2", seed=5))
    return {
        "one camera, JPEG": convert(seq, root / "jpeg", "mcap", "jpeg").path,
        "one camera, raw rgb8": convert(seq, root / "raw", "mcap", "rgb8").path,
        "two cameras": two_camera_recording(root / "two.mcap", seq, seq2),
    }


@pytest.mark.parametrize("case", ["one camera, JPEG", "one camera, raw rgb8", "two cameras"])
def test_motion_estimated_ahead_gives_the_outputs_of_the_main_thread(
    recordings: dict[str, Path], tmp_path: Path, case: str
) -> None:
    path = recordings[case]
    topics = [LEFT, RIGHT] if case == "two cameras" else []
    runs = {}
    for workers in (0, 1, 2):
        options = ProcessOptions(decode_workers=workers, image_topics=topics)
        summary = process_recording(path, tmp_path / f"w{workers}", options)
        runs[workers] = (summary, Path(summary.outputs["summary"]).parent)
    base_summary, base = runs[0]
    assert base_summary.timings_s.get("motion", 0.0) == 0.0  # estimated by the tracker itself
    assert sum(c.frames_decoded for c in base_summary.cameras) > 10
    for workers in (1, 2):
        summary, out = runs[workers]
        assert summary.timings_s["motion"] > 0.0, case  # estimated ahead
        for name in TABLES:
            assert pq.read_table(out / f"{name}.parquet").equals(pq.read_table(base / f"{name}.parquet")), (
                case,
                workers,
                name,
            )
        assert messages_of(out / "annotated.mcap") == messages_of(base / "annotated.mcap"), (case, workers)
        assert [c.tracks for c in summary.cameras] == [c.tracks for c in base_summary.cameras]
        assert [c.motion_failures for c in summary.cameras] == [
            c.motion_failures for c in base_summary.cameras
        ]
