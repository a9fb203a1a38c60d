"""The built-in default job, in a package of its own: a synthetic vineyard row, its robot's sensors, the run.

:mod:`~agrisort_logs.demo.spec` says what to render, :mod:`~agrisort_logs.demo.scene` renders the row (a MOT
sequence with ground truth), :mod:`~agrisort_logs.demo.sensors` writes the robot's depth, CameraInfo, GNSS
and row topics, and :mod:`~agrisort_logs.demo.run` records, processes and scores it (``agrisort-logs demo``).
"""

from agrisort_logs.demo.run import DemoRun, demo_run, run_demo, yield_with_truth
from agrisort_logs.demo.scene import render_demo
from agrisort_logs.demo.sensors import DemoSensors
from agrisort_logs.demo.spec import DemoSpec

__all__ = ["DemoRun", "DemoSensors", "DemoSpec", "demo_run", "render_demo", "run_demo", "yield_with_truth"]
