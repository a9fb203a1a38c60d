"""``agrisort-logs inspect``: what is in a recording, and which topics ``process`` would use."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agrisort_logs.recording.imagedecode import compressed_size
from agrisort_logs.recording.messages import MessageDecoder
from agrisort_logs.recording.model import RecordingKind, TopicInfo
from agrisort_logs.recording.opening import open_recording
from agrisort_logs.recording.topics import find_cameras

__all__ = ["InspectReport", "TopicReport", "inspect_recording"]


@dataclass
class TopicReport:
    """One topic of the recording."""

    topic: str
    msgtype: str
    encoding: str
    count: int | None
    role: str = ""
    image: str = ""
    connections: int = 1
    """The recording's channels (MCAP) or connections (bags) of this topic, merged into this row."""


@dataclass
class InspectReport:
    """The recording's topics and the candidates for ``process``."""

    path: str
    kind: RecordingKind
    profile: str
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    topics: list[TopicReport] = field(default_factory=list)
    image_topics: dict[str, str] = field(default_factory=dict)
    detection_topics: list[str] = field(default_factory=list)
    truncated: bool = False
    damage: list[str] = field(default_factory=list)
    summary_sections: list[str] | None = None
    """An MCAP's summary sections ("schemas", "channels", "statistics"...; [] for none, ["damaged"]); None
    for bags."""

    def to_json(self) -> str:
        """The report as JSON."""
        return json.dumps(asdict(self), indent=2)

    def to_text(self) -> str:
        """The report as a readable table."""
        lines = [f"recording: {self.path} ({self.kind}{', profile ' + self.profile if self.profile else ''})"]
        if self.start_ns is not None:
            lines.append(f"time range: {self.start_ns} .. {self.end_ns} ns ({self.duration_s:.2f} s)")
        if self.summary_sections is not None:
            lines.append(f"summary: {', '.join(self.summary_sections) or 'none'}")
        lines += ["", "| topic | type | encoding | messages | role | image |", "|---|---|---|---|---|---|"]
        for t in self.topics:
            count = "?" if t.count is None else str(t.count)
            if t.connections > 1:
                count += f" ({t.connections} connections)"
            lines.append(f"| {t.topic} | {t.msgtype} | {t.encoding} | {count} | {t.role} | {t.image} |")
        colour = [t for t, k in self.image_topics.items() if k == "color"]
        lines.append("")
        if len(colour) == 1:
            lines.append(f"camera: {colour[0]} (chosen automatically by process)")
        elif colour:
            lines.append(f"cameras: {', '.join(colour)} (pick with --image-topic, repeatable)")
        else:
            lines.append("cameras: none found (no colour image topic)")
        lines.append(f"detection topics: {', '.join(self.detection_topics) or 'none'}")
        if self.truncated:
            lines.append("truncated: yes; " + "; ".join(self.damage))
        return "\n".join(lines)


def inspect_recording(path: str | Path) -> InspectReport:
    """Describe a recording: topics, types, counts, time range, candidate image and detection topics.

    Raises:
        RecordingError: The recording cannot be read.
    """
    with open_recording(path) as rec:
        decoder = MessageDecoder(rec.ros_version)
        cams = find_cameras(rec, decoder)
        tr = rec.time_range
        report = InspectReport(
            path=str(rec.path),
            kind=rec.kind,
            profile=rec.profile,
            start_ns=None if tr is None else tr[0],
            end_ns=None if tr is None else tr[1],
            duration_s=0.0 if tr is None else (tr[1] - tr[0]) * 1e-9,
        )
        report.summary_sections = rec.summary_sections
        for infos in _by_topic(rec.topics.values()):
            info = infos[0]
            item = TopicReport(
                info.topic,
                _joined(i.msgtype for i in infos),
                _joined(i.encoding for i in infos),
                None if all(i.count is None for i in infos) else sum(i.count or 0 for i in infos),
                connections=len(infos),
            )
            cam = cams.get(info.topic)
            if cam is not None and any(cam.info.id == i.id for i in infos):
                item.role = f"image ({cam.kind or 'unknown'})"
                report.image_topics[info.topic] = cam.kind or "unknown"
                img = cam.first
                if img is not None:
                    size: Any = (img.width, img.height) if not img.compressed else compressed_size(img.data)
                    item.image = img.encoding + (f" {size[0]}x{size[1]}" if size else "")
            elif any(i.msgtype.endswith("/Detection2DArray") for i in infos):
                item.role = "detections"
                if info.topic not in report.detection_topics:
                    report.detection_topics.append(info.topic)
            report.topics.append(item)
        report.truncated = rec.truncated
        report.damage = [d.reason for d in rec.damage]
    return report


def _by_topic(infos: Iterable[TopicInfo]) -> list[list[TopicInfo]]:
    """The channels or connections grouped by topic name (one row each), sorted by topic, ids in order."""
    groups: dict[str, list[TopicInfo]] = {}
    for info in sorted(infos, key=lambda t: (t.topic, t.id)):
        groups.setdefault(info.topic, []).append(info)
    return list(groups.values())


def _joined(values: Iterable[str]) -> str:
    """The distinct values in first-seen order, joined with " | " (one value where all agree)."""
    return " | ".join(dict.fromkeys(values))
