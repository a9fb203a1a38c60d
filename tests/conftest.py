from __future__ import annotations

from pathlib import Path

import pytest

from agrisort_logs.demo import DemoSpec, render_demo

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def demo_seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small rendered demo row (MOT layout), shared by the tests that only read it."""
    spec = DemoSpec(frames=60, width=640, height=360, bunches=12)
    return render_demo(tmp_path_factory.mktemp("demo"), spec)
