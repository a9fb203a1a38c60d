"""The ROS 2 messages ``process`` writes for every frame, serialised straight to CDR bytes.

Building a rosbags message object per box (a dozen per track: points, colours, poses, hypotheses) and
serialising it costs about 0.7 ms a frame for each of ``ImageAnnotations`` and ``Detection2DArray`` with
twenty tracks; packing the same fields directly costs a tenth of that. The bytes are rosbags' own: little-
endian CDR (XCDR1, what rosbags' ``serialize_cdr`` writes on a little-endian machine), each primitive
aligned to its size from the end of the four-byte encapsulation header, strings with their terminating NUL.
The layouts are those :func:`agrisort_logs.rosmsgs.definitions.make_typestore` registers (foxglove_msgs,
vision_msgs 4.x); :func:`fits` tells whether a type store holds exactly those, and the encoders fall back
to rosbags where it does not (and on a big-endian machine). ``tests/rosmsgs/test_cdrwrite.py`` checks the
bytes against rosbags'.
"""

from __future__ import annotations

import struct
import sys
from collections.abc import Sequence
from typing import Any

from rosbags.typesys.store import Typestore

__all__ = ["CdrBuffer", "annotations_cdr", "detections_cdr", "fits"]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_F64 = tuple(struct.Struct(f"<{n}d") for n in range(9))
_ZEROS = bytes(8)
_POINTS = struct.Struct("<iIB3xI8d4dI4x4dd")
"""A PointsAnnotation of four points and no outline colours, starting 8-aligned: its time, type, points,
outline colour, (empty) outline colours, fill colour and thickness, with CDR's padding."""

# What the fast encoders assume, type by type: (field name, field type) in order, as rosbags lists them.
_LAYOUTS: dict[str, tuple[tuple[str, str], ...]] = {
    "foxglove_msgs/msg/ImageAnnotations": (
        ("circles", "foxglove_msgs/msg/CircleAnnotation[]"),
        ("points", "foxglove_msgs/msg/PointsAnnotation[]"),
        ("texts", "foxglove_msgs/msg/TextAnnotation[]"),
    ),
    "foxglove_msgs/msg/PointsAnnotation": (
        ("timestamp", "builtin_interfaces/msg/Time"),
        ("type", "uint8"),
        ("points", "foxglove_msgs/msg/Point2[]"),
        ("outline_color", "foxglove_msgs/msg/Color"),
        ("outline_colors", "foxglove_msgs/msg/Color[]"),
        ("fill_color", "foxglove_msgs/msg/Color"),
        ("thickness", "float64"),
    ),
    "foxglove_msgs/msg/TextAnnotation": (
        ("timestamp", "builtin_interfaces/msg/Time"),
        ("position", "foxglove_msgs/msg/Point2"),
        ("text", "string"),
        ("font_size", "float64"),
        ("text_color", "foxglove_msgs/msg/Color"),
        ("background_color", "foxglove_msgs/msg/Color"),
    ),
    "foxglove_msgs/msg/Color": (("r", "float64"), ("g", "float64"), ("b", "float64"), ("a", "float64")),
    "foxglove_msgs/msg/Point2": (("x", "float64"), ("y", "float64")),
    "vision_msgs/msg/Detection2DArray": (
        ("header", "std_msgs/msg/Header"),
        ("detections", "vision_msgs/msg/Detection2D[]"),
    ),
    "vision_msgs/msg/Detection2D": (
        ("header", "std_msgs/msg/Header"),
        ("results", "vision_msgs/msg/ObjectHypothesisWithPose[]"),
        ("bbox", "vision_msgs/msg/BoundingBox2D"),
        ("id", "string"),
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        ("hypothesis", "vision_msgs/msg/ObjectHypothesis"),
        ("pose", "geometry_msgs/msg/PoseWithCovariance"),
    ),
    "vision_msgs/msg/ObjectHypothesis": (("class_id", "string"), ("score", "float64")),
    "vision_msgs/msg/BoundingBox2D": (
        ("center", "vision_msgs/msg/Pose2D"),
        ("size_x", "float64"),
        ("size_y", "float64"),
    ),
    "vision_msgs/msg/Pose2D": (("position", "vision_msgs/msg/Point2D"), ("theta", "float64")),
    "vision_msgs/msg/Point2D": (("x", "float64"), ("y", "float64")),
    "geometry_msgs/msg/PoseWithCovariance": (
        ("pose", "geometry_msgs/msg/Pose"),
        ("covariance", "float64[36]"),
    ),
    "geometry_msgs/msg/Pose": (
        ("position", "geometry_msgs/msg/Point"),
        ("orientation", "geometry_msgs/msg/Quaternion"),
    ),
    "geometry_msgs/msg/Point": (("x", "float64"), ("y", "float64"), ("z", "float64")),
    "geometry_msgs/msg/Quaternion": (("x", "float64"), ("y", "float64"), ("z", "float64"), ("w", "float64")),
    "std_msgs/msg/Header": (("stamp", "builtin_interfaces/msg/Time"), ("frame_id", "string")),
    "builtin_interfaces/msg/Time": (("sec", "int32"), ("nanosec", "uint32")),
}


def _spell(desc: Any) -> str:
    """A rosbags field description as ``pkg/msg/Type``, ``float64``, ``T[]`` or ``T[N]``."""
    kind, rest = desc
    name = getattr(kind, "name", str(kind))
    if name == "NAME":
        return str(rest)
    if name == "BASE":
        return str(rest[0])
    sub, length = rest
    return f"{_spell(sub)}[{length if name == 'ARRAY' else ''}]"


def fits(store: Typestore, msgtype: str) -> bool:
    """True when ``store`` defines ``msgtype`` and every type in it as the fast encoders write them."""
    if sys.byteorder != "little":
        return False
    todo, seen = [msgtype], set()
    while todo:
        t = todo.pop()
        if t in seen:
            continue
        seen.add(t)
        want = _LAYOUTS.get(t)
        if want is None:
            return t == "foxglove_msgs/msg/CircleAnnotation"  # always written empty
        fields = store.fielddefs.get(t)
        if fields is None or tuple((n, _spell(d)) for n, d in fields[1]) != want:
            return False
        todo.extend(ft.rstrip("[]") for _, ft in want if "/" in ft)
    return True


class CdrBuffer:
    """Little-endian CDR being written: primitives aligned to their size from the end of the header."""

    def __init__(self) -> None:
        self.buf = bytearray(_HEADER)

    def _align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += _ZEROS[:pad]

    def u8(self, value: int) -> None:
        """One unsigned byte."""
        self.buf.append(value)

    def u32(self, value: int) -> None:
        """A uint32 (a sequence's length, say)."""
        self._align(4)
        self.buf += _U32.pack(value)

    def time(self, sec: int, nanosec: int) -> None:
        """A ``builtin_interfaces/msg/Time``."""
        self._align(4)
        self.buf += _TIME.pack(sec, nanosec)

    def f64(self, *values: float) -> None:
        """Consecutive float64 fields (at most eight)."""
        self._align(8)
        self.buf += _F64[len(values)].pack(*values)

    def string(self, text: str) -> None:
        """A string: its length with the NUL, its UTF-8 bytes, the NUL."""
        data = text.encode()
        self.u32(len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def raw(self, data: bytes, align: int) -> None:
        """Bytes packed elsewhere whose first field is aligned to ``align``."""
        self._align(align)
        self.buf += data


Rgba = tuple[float, float, float, float]


def annotations_cdr(
    sec: int,
    nanosec: int,
    tracks: Sequence[tuple[tuple[float, float, float, float], str, Rgba, Rgba, float, Rgba]],
    text_rgba: Rgba,
    font_size: float,
    points_type: int,
) -> bytes:
    """A ``foxglove_msgs/msg/ImageAnnotations`` of one ``LINE_LOOP`` and one label per track.

    Args:
        sec: The stamp's seconds.
        nanosec: Its nanoseconds.
        tracks: Per track: the box (x1, y1, x2, y2), its label, its outline colour, its fill colour, the
            outline's thickness and the label's background colour.
        text_rgba: The labels' colour.
        font_size: The labels' size.
        points_type: The points annotations' type.
    """
    w = CdrBuffer()
    w.u32(0)  # circles
    w.u32(len(tracks))
    # every PointsAnnotation starts 8-aligned (after the two counts, and after one another): one layout
    pack = _POINTS.pack
    for (x1, y1, x2, y2), _, outline, fill, thickness, _ in tracks:
        w.buf += pack(
            sec, nanosec, points_type, 4, x1, y1, x2, y1, x2, y2, x1, y2, *outline, 0, *fill, thickness
        )
    w.u32(len(tracks))
    for (x1, y1, _, _), text, _, _, _, background in tracks:
        w.time(sec, nanosec)
        w.f64(x1, y1)
        w.string(text)
        w.f64(font_size, *text_rgba)
        w.f64(*background)
    return bytes(w.buf)


_POSE = struct.pack("<43d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, *([0.0] * 36))
"""An identity pose (position, orientation x, y, z, w) and its zero covariance, packed (8-aligned)."""


def detections_cdr(
    sec: int,
    nanosec: int,
    frame_id: str,
    rows: Sequence[tuple[tuple[float, float, float, float], float, str, str]],
) -> bytes:
    """A ``vision_msgs/msg/Detection2DArray`` (4.x) with one hypothesis and an identity pose per detection.

    Args:
        sec: The headers' stamp seconds.
        nanosec: Their nanoseconds.
        frame_id: The headers' frame id.
        rows: Per detection: the box centre and size (cx, cy, w, h), the score, the track id and the class.
    """
    w = CdrBuffer()
    w.time(sec, nanosec)
    w.string(frame_id)
    w.u32(len(rows))
    for (cx, cy, bw, bh), score, track_id, class_id in rows:
        w.time(sec, nanosec)
        w.string(frame_id)
        w.u32(1)  # results
        w.string(class_id)
        w.f64(score)
        w.raw(_POSE, 8)
        w.f64(cx, cy, 0.0, bw, bh)
        w.string(track_id)
    return bytes(w.buf)
