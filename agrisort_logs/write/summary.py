"""``summary.json``: what a ``process`` run read, tracked and wrote, per recording and per camera."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agrisort_logs.errors import OutputError
from agrisort_logs.files import atomic_path
from agrisort_logs.finite import finite_json

__all__ = ["CameraSummary", "ProcessSummary", "write_summary"]


@dataclass
class CameraSummary:
    """What happened to one image topic."""

    image_topic: str
    msgtype: str
    detections_source: str
    annotations_topic: str
    tracks_topic: str
    width: int = 0
    height: int = 0
    frames_read: int = 0
    frames_decoded: int = 0
    frames_skipped: int = 0
    skipped: list[dict[str, Any]] = field(default_factory=list)
    frames_without_detections: int = 0
    detections: int = 0
    tracks: int = 0
    track_rows: int = 0
    motion_failures: int = 0
    detections_dropped: dict[str, int] = field(default_factory=dict)
    pairing: dict[str, Any] = field(default_factory=dict)
    tracks_before_stitching: int = 0
    merges: list[dict[str, Any]] = field(default_factory=list)
    track_count_topic: str = ""
    loop_closures: dict[str, Any] = field(default_factory=dict)


@dataclass
class ProcessSummary:
    """The run, as written to summary.json."""

    recording: str
    kind: str
    software_version: str
    outputs: dict[str, str]
    cameras: list[CameraSummary]
    messages_read: int = 0
    messages_written: int = 0
    truncated: bool = False
    damage: list[str] = field(default_factory=list)
    tracker: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    output_name: str = ""
    output_name_reason: str = ""
    bunches: int = 0
    rows: dict[str, int] = field(default_factory=dict)
    unassigned_bunches: int = 0
    sensors: dict[str, Any] = field(default_factory=dict)
    detector: dict[str, Any] = field(default_factory=dict)

    def to_json(self, indent: int | None = 2) -> str:
        """The summary as JSON, indented by ``indent`` (None: on one line, as JSON lines need)."""
        return json.dumps(finite_json(asdict(self)), indent=indent, sort_keys=False, allow_nan=False)


def write_summary(path: Path, summary: ProcessSummary) -> None:
    """Write ``summary.json`` whole or not at all.

    Raises:
        OutputError: The file cannot be written.
    """
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(summary.to_json() + "\n", encoding="utf-8")
    except OSError as err:
        raise OutputError(f"{path}: cannot write ({err.strerror})") from err
