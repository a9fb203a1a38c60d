"""The side streams of a ``process`` run that the counting stage needs: the row topic, GNSS fixes, depth.

:class:`RowOptions` says where rows come from (the recording's name, a metadata value, a time-range CSV, a
row topic, or GNSS fixes against a row map) and where the depth is; :class:`Sensors` finds those topics in
the recording, reads their messages as the run goes (:meth:`Sensors.on_message`), measures each tracked
box's distance and size in the nearest depth frame (:meth:`Sensors.sizes`), and at the end gives the row
timeline and the GNSS track (:meth:`Sensors.timeline`, :meth:`Sensors.gnss`).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.count import (
    CameraInfoError,
    DepthBuffer,
    GnssTrack,
    Intrinsics,
    RowMap,
    RowTimeline,
    box_depth_m,
    box_size_cm,
    decode_depth,
    row_from_metadata,
)
from agrisort_logs.errors import EncodingError, FrameError, MessageError, TopicError, UsageError
from agrisort_logs.recording import MessageDecoder, RawMessage, Recording, TopicInfo
from agrisort_logs.recording.images import IMAGE_TYPES, image_message, stamp_ns

__all__ = ["DEPTH_TOLERANCE_NS", "RowOptions", "Sensors"]

log = logging.getLogger(__name__)

DEPTH_TOLERANCE_NS = 20_000_000
"""Largest stamp difference between a colour frame and the depth frame its boxes are measured in."""

_ROW_TYPES = ("std_msgs/msg/String", "std_msgs/msg/Int32")
_GNSS_TYPE = "sensor_msgs/msg/NavSatFix"
_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_AUTO_DEPTH = "aligned_depth_to_color"  # RealSense's depth registered to the colour camera


@dataclass
class RowOptions:
    """Which vineyard row each part of a recording belongs to, and where its depth is.

    Rows come from, in order of precedence: ``row_topic``, ``rows_csv``, ``row_from_metadata``, ``row_id``,
    else the recording's output name (one recording per row). With ``gnss_topic`` and ``row_map`` each
    bunch goes to the nearest row line within ``gnss_tolerance_m`` of where the robot was when the bunch
    was best seen, whatever the other sources say.

    Attributes:
        row_id: The row of the whole recording.
        row_from_metadata: A metadata key (MCAP metadata ``name/key``, or a key) holding the row id.
        rows_csv: A CSV of time ranges (recording, row_id, start, end).
        row_topic: A std_msgs/String or std_msgs/Int32 topic whose latest value is the current row.
        gnss_topic: A sensor_msgs/NavSatFix topic.
        row_map: A GeoJSON of row lines (LineString features with a ``row_id`` property).
        gnss_tolerance_m: Largest distance from a row line for a bunch to belong to the row.
        depth_topic: Depth aligned to the colour camera (16UC1 mm, 32FC1 m, or compressedDepth); None:
            the recording's ``.../aligned_depth_to_color/...`` topic if it has one; "": no depth.
        camera_info_topic: The colour camera's CameraInfo; None: the ``camera_info`` beside the colour
            (or depth) image topic.
        camera_side: Which way the depth camera looks from the robot, "left" or "right": with GNSS, a
            row map and depth, its bunches get a place on their row, and sightings of one bunch from
            another side or pass (in ``yield`` over several recordings) count once.
    """

    row_id: str | None = None
    row_from_metadata: str | None = None
    rows_csv: Path | None = None
    row_topic: str | None = None
    gnss_topic: str | None = None
    row_map: Path | None = None
    gnss_tolerance_m: float = 3.0
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    camera_side: str | None = None

    def as_settings(self) -> dict[str, Any]:
        """The options as JSON-ready values, for the tables' metadata and the summary."""
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}


def _one(rec: Recording, topic: str, types: tuple[str, ...], flag: str) -> list[TopicInfo]:
    found = [t for t in rec.topics.values() if t.topic == topic]
    if not found:
        names = ", ".join(sorted({t.topic for t in rec.topics.values() if t.msgtype in types})) or "none"
        raise TopicError(
            f"{rec.path}: no topic {topic} ({flag}); topics of type {' or '.join(types)}: {names}"
        )
    bad = [t for t in found if t.msgtype not in types]
    if bad:
        raise TopicError(
            f"{rec.path}: {topic} is a {bad[0].msgtype} topic, {flag} needs {' or '.join(types)}"
        )
    return found


def _camera_info_beside(rec: Recording, image_topic: str) -> str | None:
    """The ``camera_info`` topic in the image topic's namespace (``/cam/color/image_raw[/compressed]``)."""
    parts = image_topic.rstrip("/").split("/")
    if parts and parts[-1] in ("compressed", "compressedDepth"):
        parts = parts[:-1]
    candidate = "/".join([*parts[:-1], "camera_info"])
    names = {t.topic for t in rec.topics.values() if t.msgtype == _INFO_TYPE}
    return candidate if candidate in names else None


class Sensors:
    """The row, GNSS and depth streams of one recording, for one camera's boxes.

    Args:
        rec: The open recording.
        decoder: Its message decoder.
        options: Where rows and depth come from.
        image_topic: The tracked camera that the depth belongs to (depth is read for one camera).
        name: The recording's output name (its row id when nothing else says).

    Raises:
        TopicError: A topic asked for is missing or of the wrong type.
        RowRangesError, RowMetadataError, RowMapError: The rows CSV, metadata or row map is unusable.
    """

    def __init__(
        self, rec: Recording, decoder: MessageDecoder, options: RowOptions, image_topic: str, name: str
    ) -> None:
        self.rec, self.decoder, self.options, self.image_topic = rec, decoder, options, image_topic
        self.name = name
        if options.row_map and not options.gnss_topic:
            raise UsageError(f"{rec.path}: --row-map needs --gnss-topic (the robot's NavSatFix topic)")
        self.row_map = RowMap.from_geojson(options.row_map) if options.row_map else None
        self._roles: dict[int, str] = {}
        if options.row_topic:
            for t in _one(rec, options.row_topic, _ROW_TYPES, "--row-topic"):
                self._roles[t.id] = "row"
        if options.gnss_topic:
            for t in _one(rec, options.gnss_topic, (_GNSS_TYPE,), "--gnss-topic"):
                self._roles[t.id] = "gnss"
        self.depth_topic = self._depth_topic()
        info_topic = options.camera_info_topic
        if self.depth_topic and info_topic is None:
            info_topic = _camera_info_beside(rec, image_topic) or _camera_info_beside(rec, self.depth_topic)
        if self.depth_topic:
            for t in _one(rec, self.depth_topic, tuple(IMAGE_TYPES), "--depth-topic"):
                self._roles[t.id] = "depth"
            if info_topic is None:
                raise TopicError(
                    f"{rec.path}: no camera_info beside {image_topic} for the depth in {self.depth_topic}; "
                    "name it with --camera-info-topic"
                )
            for t in _one(rec, info_topic, (_INFO_TYPE,), "--camera-info-topic"):
                self._roles[t.id] = "info"
        self.camera_info_topic = info_topic if self.depth_topic else None
        self._rows: tuple[list[int], list[str]] = ([], [])
        self._fixes: tuple[list[int], list[float], list[float], list[int]] = ([], [], [], [])
        self.depth = DepthBuffer()
        self.intrinsics: Intrinsics | None = None
        self.depth_frames = 0
        self.depth_frames_bad = 0
        self.boxes_measured = 0
        self.skipped: dict[str, int] = {}
        """Messages of each stream (row, gnss, depth, info) that could not be used."""

    def _depth_topic(self) -> str | None:
        asked = self.options.depth_topic
        if asked is not None:
            return asked or None
        auto = sorted(
            {t.topic for t in self.rec.topics.values() if _AUTO_DEPTH in t.topic and t.msgtype in IMAGE_TYPES}
        )
        return auto[0] if len(auto) == 1 else None

    @property
    def topic_ids(self) -> set[int]:
        """The topics this reads."""
        return set(self._roles)

    def on_message(self, msg: RawMessage) -> None:
        """Read one message of a side stream (a bad one is skipped with a warning)."""
        info = self.rec.topics[msg.topic_id]
        role = self._roles[msg.topic_id]
        try:
            obj = self.decoder.decode(info, msg.data)
            if role == "row":
                self._rows[0].append(_stamp(obj, msg.log_time))
                self._rows[1].append(str(obj.data))
            elif role == "gnss":
                f = self._fixes
                f[0].append(_stamp(obj, msg.log_time))
                f[1].append(float(obj.latitude))
                f[2].append(float(obj.longitude))
                f[3].append(int(obj.status.status))
            elif role == "info":
                if self.intrinsics is None:
                    self.intrinsics = Intrinsics.from_camera_info(obj)
            else:
                img = image_message(info.msgtype, obj, encoding=info.encoding)
                self.depth.add(img.stamp_ns or msg.log_time, decode_depth(img))
                self.depth_frames += 1
        except (
            MessageError,
            FrameError,
            EncodingError,
            CameraInfoError,
            AttributeError,
            TypeError,
            ValueError,
        ) as err:
            if role == "depth":
                self.depth_frames_bad += 1
            if role == "depth" and isinstance(err, EncodingError):
                raise type(err)(f"{self.rec.path}: {info.topic}: {err}") from err
            self.skipped[role] = self.skipped.get(role, 0) + 1
            if self.skipped[role] > 1:  # one warning per stream; summary.json counts them all
                return
            if role == "info":  # no sizes until a usable one comes; the rest of the recording is kept
                log.warning(
                    "%s: %s: %s; bunch sizes stay empty until a usable one comes",
                    self.rec.path,
                    info.topic,
                    err,
                )
                return
            log.warning(
                "%s: a %s message on %s skipped: %s (any more are counted in summary.json, sensors.skipped)",
                self.rec.path,
                role,
                info.topic,
                err,
            )

    def sizes(
        self, stamp_ns: int, boxes: NDArray[np.float64], image_size: tuple[int, int]
    ) -> NDArray[np.float32]:
        """(N, 3) depth_m, width_cm, height_cm of boxes [x1, y1, x2, y2] of a frame (NaN where unknown)."""
        out = np.full((len(boxes), 3), np.nan, np.float32)
        if not self.depth_topic or self.intrinsics is None or not len(boxes):
            return out
        depth = self.depth.nearest(stamp_ns, DEPTH_TOLERANCE_NS)
        if depth is None:
            return out
        intr = self.intrinsics
        if (intr.width, intr.height) != image_size:
            intr = intr.scaled(*image_size)
        for i, box in enumerate(boxes):
            d = box_depth_m(depth, box, image_size=image_size)
            if d is not None:
                w, h = box_size_cm(box, d, intr)
                with np.errstate(over="ignore"):  # beyond float32: inf, written as null (finite.py)
                    out[i] = (d, w, h)
                self.boxes_measured += 1
        return out

    def timeline(self) -> RowTimeline:
        """Which row each moment belongs to, from the strongest source the options give."""
        o = self.options
        if o.row_topic:
            return RowTimeline.from_values(np.array(self._rows[0], np.int64), self._rows[1])
        if o.rows_csv:
            return RowTimeline.from_csv(o.rows_csv, self.name)
        if o.row_from_metadata:
            meta = dict(self.rec.metadata())
            return RowTimeline.single(row_from_metadata(meta, o.row_from_metadata, self.rec.path))
        if o.row_id:
            return RowTimeline.single(o.row_id)
        if o.gnss_topic and o.row_map:  # the rows are the map's: a bunch without a position has none
            return RowTimeline([], [])
        return RowTimeline.single(self.name)

    def why_unassigned(self) -> str:
        """Why no bunch got a row, as far as the row sources tell ("" when they do not say)."""
        o = self.options
        if o.gnss_topic and o.row_map:
            fixes, usable = len(self._fixes[0]), self.gnss_usable()
            if not fixes:
                return f"no NavSatFix message on {o.gnss_topic}"
            if not usable:
                return (
                    f"none of the {fixes} fixes on {o.gnss_topic} is usable (no fix, or a position that is "
                    "not finite)"
                )
            return (
                f"no position of the {usable} usable fixes on {o.gnss_topic} is within "
                f"{o.gnss_tolerance_m:g} m of a row line of {o.row_map} (check that the map is of this "
                "vineyard and its coordinates are [longitude, latitude], as GeoJSON has them)"
            )
        if o.row_topic:
            if not self._rows[0]:
                return f"no message on {o.row_topic}"
            return f"every row value on {o.row_topic} is empty or came after the bunches were seen"
        if o.rows_csv:
            return (
                f"no time range of {o.rows_csv} for {self.name} covers the bunches' stamps (check its "
                "recording names, dates and times)"
            )
        return ""

    def gnss_usable(self) -> int:
        """The GNSS fixes that are kept (a fix, a finite position in range)."""
        track = self.gnss()
        return 0 if track is None else len(track.stamps_ns)

    def gnss(self) -> GnssTrack | None:
        """The robot's fixes (None without a GNSS topic)."""
        if not self.options.gnss_topic:
            return None
        f = self._fixes
        return GnssTrack(np.array(f[0], np.int64), np.array(f[1]), np.array(f[2]), np.array(f[3]))

    def report(self) -> dict[str, Any]:
        """What was read, for the summary."""
        return {
            "row_source": self._row_source(),
            "row_topic": self.options.row_topic,
            "row_messages": len(self._rows[0]),
            "gnss_topic": self.options.gnss_topic,
            "gnss_fixes": len(self._fixes[0]),
            "gnss_fixes_usable": self.gnss_usable() if self.options.gnss_topic else 0,
            "row_map": str(self.options.row_map) if self.options.row_map else None,
            "depth_topic": self.depth_topic,
            "camera_info_topic": self.camera_info_topic,
            "skipped": dict(sorted(self.skipped.items())),
            "depth_frames": self.depth_frames,
            "depth_frames_skipped": self.depth_frames_bad,
            "boxes_with_depth": self.boxes_measured,
        }

    def _row_source(self) -> str:
        o = self.options
        if o.gnss_topic and o.row_map:
            return "gnss"
        for source, value in (
            ("topic", o.row_topic),
            ("csv", o.rows_csv),
            ("metadata", o.row_from_metadata),
            ("option", o.row_id),
        ):
            if value:
                return source
        return "recording name"


def _stamp(obj: Any, log_time: int) -> int:
    """A message's header stamp in ns (its log time where it has no header, or a zero stamp)."""
    header = getattr(obj, "header", None)
    return (stamp_ns(header.stamp) if header is not None else 0) or log_time
