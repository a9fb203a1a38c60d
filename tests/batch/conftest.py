"""The batch tests' fixtures: real recordings (one corrupt) and each one's reference outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
from batch.kit import GOOD, recording_of

from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from converters.recording import sequence_to_recording


@pytest.fixture(scope="session")
def recs(demo_seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of recordings: a.mcap, b.mcap, c.mcap, sub/d.mcap, e/ (ROS 2 bag) and a corrupt bad.mcap."""
    root = tmp_path_factory.mktemp("recs")
    for name, frames in (("a", 60), ("b", 45), ("c", 36)):
        sequence_to_recording(demo_seq, root / f"{name}.mcap", max_frames=frames)
    (root / "sub").mkdir()
    sequence_to_recording(demo_seq, root / "sub" / "d.mcap", max_frames=30, start_ns=2_000_000_000_000)
    sequence_to_recording(demo_seq, root / "e", fmt="ros2-mcap", max_frames=24)
    data = bytearray((root / "a.mcap").read_bytes())
    data[:8] = b"GARBLED!"  # no MCAP magic: not a recording
    (root / "bad.mcap").write_bytes(bytes(data))
    (root / "notes.txt").write_text("not a recording\n")
    return root


@pytest.fixture(scope="session")
def reference(recs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Each good recording processed alone by process_recording (the outputs a batch must match)."""
    out = tmp_path_factory.mktemp("reference")
    for name in GOOD:
        process_recording(recording_of(recs, name), out, ProcessOptions(), name=name)
    return out
