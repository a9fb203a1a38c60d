"""The tracker's assignment function: scipy's own, without importing scipy.optimize at start-up."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

CHECK = """
import sys
import agrisort_logs.pipeline.process, tracker
assert "scipy.optimize" not in sys.modules, "scipy.optimize was imported"
from tracker.association import assign
import numpy as np
res = assign(np.array([[0.9, 0.1], [0.8, 0.7]]), 0.3)
assert (res.rows.tolist(), res.cols.tolist()) == ([0, 1], [0, 1])
import scipy.optimize
from tracker.lsap import linear_sum_assignment
assert linear_sum_assignment is scipy.optimize.linear_sum_assignment
print("ok")
"""


@pytest.mark.slow
def test_a_process_run_starts_without_scipy_optimize_and_assigns_with_scipys_function() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK], cwd=REPO, capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
