from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from agrisort_logs.demo import DemoSpec, render_demo

# CI runs the property tests on a fixed set of examples (derandomized), so that a submission's CI is
# reproducible; a local run draws new examples each time and so keeps looking for new failures.
settings.register_profile("ci", derandomize=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def demo_seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small rendered demo row (MOT layout), shared by the tests that only read it."""
    spec = DemoSpec(frames=60, width=640, height=360, bunches=12)
    return render_demo(tmp_path_factory.mktemp("demo"), spec)
