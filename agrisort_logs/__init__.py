"""agrisort-logs: offline AgriSORT tracking of grape bunches in field recordings.

The entry points for Python, importable from here::

    from agrisort_logs import AgriSORT, TrackerConfig, process_recording, read_frames

- :func:`read_frames`: a recording's frames in order, each with its detections and decoded image;
- :func:`process_recording` (with :class:`ProcessOptions`): the whole ``agrisort-logs process`` job;
- :func:`open_recording`: a recording's raw messages in log-time order (MCAP, ROS 2 bag, ROS 1 bag);
- :class:`AgriSORT` and :class:`TrackerConfig`: the tracker (package ``tracker``, no I/O).

They are imported on first use, so that ``import agrisort_logs`` (and the command line's start) stays
light. Each stage's own package has the rest: ``agrisort_logs.recording``, ``.detect``, ``.write``,
``.count``, ``.pipeline``.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from agrisort_logs.pipeline import (
        CameraFrame,
        ProcessOptions,
        ProcessSummary,
        process_recording,
        read_frames,
    )
    from agrisort_logs.recording import open_recording
    from tracker import AgriSORT, TrackerConfig

_LAZY = {
    "AgriSORT": "tracker",
    "TrackerConfig": "tracker",
    "CameraFrame": "agrisort_logs.pipeline",
    "ProcessOptions": "agrisort_logs.pipeline",
    "ProcessSummary": "agrisort_logs.pipeline",
    "process_recording": "agrisort_logs.pipeline",
    "read_frames": "agrisort_logs.pipeline",
    "open_recording": "agrisort_logs.recording",
}

__all__ = [
    "AgriSORT",
    "CameraFrame",
    "ProcessOptions",
    "ProcessSummary",
    "TrackerConfig",
    "__version__",
    "open_recording",
    "process_recording",
    "read_frames",
]


def __getattr__(name: str) -> Any:
    """Import an entry point on first use (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'agrisort_logs' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names, the lazy entry points included."""
    return sorted(set(globals()) | set(__all__))
