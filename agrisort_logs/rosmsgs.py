"""ROS message definitions, serialisation and decoding for the messages agrisort-logs reads and writes.

The tracker writes its tracks back into recordings as ``foxglove_msgs/msg/ImageAnnotations`` (drawn by
Foxglove on top of the image) and ``vision_msgs/msg/Detection2DArray`` (machine-readable). Neither package
is in rosbags' bundled stores, so this module carries their released ``.msg`` definitions (comments dropped,
fields copied in their released order) and registers them in a fresh rosbags typestore per call:

* ``foxglove_msgs`` from github.com/foxglove/schemas (package ``ros_foxglove_msgs``), in its ROS 2 flavour
  (``builtin_interfaces/Time timestamp``) and its ROS 1 flavour (``time timestamp``).
* ``vision_msgs`` 4.x as released for ROS 2 Humble (``bbox.center.position.x``, ``results[i].hypothesis``,
  ``Detection2D.id``) and 0.0.2 as released for ROS 1 Noetic (``bbox.center.x`` on a ``geometry_msgs/Pose2D``,
  ``results[i].id`` an ``int64``, a ``source_img`` field, and no track id field).

:func:`decode_detections` reads a deserialised ``Detection2DArray`` of any of these layouts, and of the
ROS 2 Foxy/Galactic (2.x/3.x) layouts, by duck typing.
"""

from __future__ import annotations

import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError

__all__ = [
    "ANNOTATIONS_TYPE",
    "DETECTIONS_TYPE",
    "FOXGLOVE_MSGS_ROS1",
    "FOXGLOVE_MSGS_ROS2",
    "POINTS_LINE_LOOP",
    "TRACK_PALETTE",
    "VISION_MSGS_ROS1",
    "VISION_MSGS_ROS2",
    "DetectionsMessage",
    "decode_detections",
    "encode_annotations",
    "encode_detections",
    "make_typestore",
    "message_definition",
    "track_color",
]

ANNOTATIONS_TYPE = "foxglove_msgs/msg/ImageAnnotations"
"""Type name of the annotation messages written for Foxglove's image panel."""

DETECTIONS_TYPE = "vision_msgs/msg/Detection2DArray"
"""Type name of the detection / track messages read and written."""

POINTS_LINE_LOOP = 2
"""``foxglove_msgs/PointsAnnotation.LINE_LOOP``: closed polygon through the points."""

# --------------------------------------------------------------------------------------------------------
# foxglove_msgs (github.com/foxglove/schemas, ros_foxglove_msgs/ros2 and ros_foxglove_msgs/ros1)
# --------------------------------------------------------------------------------------------------------

_FOXGLOVE_COLOR = """\
float64 r
float64 g
float64 b
float64 a
"""

_FOXGLOVE_POINT2 = """\
float64 x
float64 y
"""

_FOXGLOVE_IMAGE_ANNOTATIONS = """\
foxglove_msgs/CircleAnnotation[] circles
foxglove_msgs/PointsAnnotation[] points
foxglove_msgs/TextAnnotation[] texts
"""

_FOXGLOVE_POINTS_ANNOTATION = """\
{time} timestamp
uint8 UNKNOWN=0
uint8 POINTS=1
uint8 LINE_LOOP=2
uint8 LINE_STRIP=3
uint8 LINE_LIST=4
uint8 type
foxglove_msgs/Point2[] points
foxglove_msgs/Color outline_color
foxglove_msgs/Color[] outline_colors
foxglove_msgs/Color fill_color
float64 thickness
"""

_FOXGLOVE_TEXT_ANNOTATION = """\
{time} timestamp
foxglove_msgs/Point2 position
string text
float64 font_size
foxglove_msgs/Color text_color
foxglove_msgs/Color background_color
"""

_FOXGLOVE_CIRCLE_ANNOTATION = """\
{time} timestamp
foxglove_msgs/Point2 position
float64 diameter
float64 thickness
foxglove_msgs/Color fill_color
foxglove_msgs/Color outline_color
"""


def _foxglove(time: str) -> Mapping[str, str]:
    return types.MappingProxyType(
        {
            "foxglove_msgs/msg/ImageAnnotations": _FOXGLOVE_IMAGE_ANNOTATIONS,
            "foxglove_msgs/msg/PointsAnnotation": _FOXGLOVE_POINTS_ANNOTATION.format(time=time),
            "foxglove_msgs/msg/TextAnnotation": _FOXGLOVE_TEXT_ANNOTATION.format(time=time),
            "foxglove_msgs/msg/CircleAnnotation": _FOXGLOVE_CIRCLE_ANNOTATION.format(time=time),
            "foxglove_msgs/msg/Point2": _FOXGLOVE_POINT2,
            "foxglove_msgs/msg/Color": _FOXGLOVE_COLOR,
        }
    )


FOXGLOVE_MSGS_ROS2: Mapping[str, str] = _foxglove("builtin_interfaces/Time")
"""Released ROS 2 ``foxglove_msgs`` definitions (type name -> ``.msg`` text) for the image annotations."""

FOXGLOVE_MSGS_ROS1: Mapping[str, str] = _foxglove("time")
"""Released ROS 1 ``foxglove_msgs`` definitions (type name -> ``.msg`` text) for the image annotations."""

# --------------------------------------------------------------------------------------------------------
# vision_msgs (github.com/ros-perception/vision_msgs): ros2 branch 4.x (Humble) and noetic 0.0.2
# --------------------------------------------------------------------------------------------------------

VISION_MSGS_ROS2: Mapping[str, str] = types.MappingProxyType(
    {
        "vision_msgs/msg/Detection2DArray": """\
std_msgs/Header header
Detection2D[] detections
""",
        "vision_msgs/msg/Detection2D": """\
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
""",
        "vision_msgs/msg/ObjectHypothesisWithPose": """\
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
""",
        "vision_msgs/msg/ObjectHypothesis": """\
string class_id
float64 score
""",
        "vision_msgs/msg/BoundingBox2D": """\
vision_msgs/Pose2D center
float64 size_x
float64 size_y
""",
        "vision_msgs/msg/Pose2D": """\
vision_msgs/Point2D position
float64 theta
""",
        "vision_msgs/msg/Point2D": """\
float64 x
float64 y
""",
    }
)
"""Released ROS 2 Humble (vision_msgs 4.x) definitions of ``Detection2DArray`` and its dependencies."""

VISION_MSGS_ROS1: Mapping[str, str] = types.MappingProxyType(
    {
        "vision_msgs/msg/Detection2DArray": """\
Header header
Detection2D[] detections
""",
        "vision_msgs/msg/Detection2D": """\
Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
sensor_msgs/Image source_img
""",
        "vision_msgs/msg/ObjectHypothesisWithPose": """\
int64 id
float64 score
geometry_msgs/PoseWithCovariance pose
""",
        "vision_msgs/msg/BoundingBox2D": """\
geometry_msgs/Pose2D center
float64 size_x
float64 size_y
""",
    }
)
"""Released ROS 1 Noetic (vision_msgs 0.0.2) definitions of ``Detection2DArray`` and its dependencies.

The Noetic ``Detection2D`` has no track id field (``is_tracking``/``tracking_id`` exist only in the ROS 2
2.x releases), so track ids are not carried in ROS 1 detection messages.
"""

# --------------------------------------------------------------------------------------------------------
# Styling
# --------------------------------------------------------------------------------------------------------

TRACK_PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
    (0.498, 0.498, 0.498),
)
"""RGB outline colours (0-1), indexed by ``track_id % len(TRACK_PALETTE)`` so a bunch keeps its colour."""

_THICKNESS_ACTIVE = 2.0
_THICKNESS_COASTING = 1.0
_OUTLINE_ALPHA_ACTIVE = 1.0
_OUTLINE_ALPHA_COASTING = 0.5
_FILL_ALPHA_ACTIVE = 0.15
_FONT_SIZE = 14.0
_TEXT_RGBA = (1.0, 1.0, 1.0, 1.0)
_BACKGROUND_ALPHA_ACTIVE = 0.6
_BACKGROUND_ALPHA_COASTING = 0.3


def track_color(track_id: int) -> tuple[float, float, float]:
    """Return the palette colour of a track.

    Args:
        track_id: Track id (any integer; negative ids wrap like Python's ``%``).

    Returns:
        The ``(r, g, b)`` colour in 0-1, the same for every frame of that track.
    """
    return TRACK_PALETTE[int(track_id) % len(TRACK_PALETTE)]


# --------------------------------------------------------------------------------------------------------
# Typestore and definitions
# --------------------------------------------------------------------------------------------------------


def _check_version(ros_version: int) -> None:
    if ros_version not in (1, 2) or isinstance(ros_version, bool):
        raise MessageError(f"unsupported ROS version {ros_version!r}: expected 1 or 2")


def make_typestore(ros_version: int) -> Typestore:
    """Create a new rosbags typestore with ``foxglove_msgs`` and ``vision_msgs`` registered.

    Args:
        ros_version: 2 for a ROS 2 Humble store (CDR), 1 for a ROS 1 Noetic store.

    Returns:
        A fresh typestore (nothing is shared between calls).

    Raises:
        MessageError: ``ros_version`` is not 1 or 2, or a definition cannot be registered.
    """
    _check_version(ros_version)
    if ros_version == 2:
        store = get_typestore(Stores.ROS2_HUMBLE)
        definitions = {**FOXGLOVE_MSGS_ROS2, **VISION_MSGS_ROS2}
    else:
        store = get_typestore(Stores.ROS1_NOETIC)
        definitions = {**FOXGLOVE_MSGS_ROS1, **VISION_MSGS_ROS1}
    try:
        typs: dict[str, Any] = {}
        for name, text in definitions.items():
            typs.update(get_types_from_msg(text, name))
        store.register(typs)
    except (TypesysError, ValueError) as err:
        raise MessageError(f"cannot register ROS {ros_version} message definitions: {err}") from err
    return store


def message_definition(store: Typestore, typename: str, ros_version: int) -> tuple[str, str]:
    """Return the full concatenated definition of a type and its ROS 1 md5sum.

    The text is the main definition followed by one block per dependency, each introduced by a line of 80
    ``=`` and a ``MSG: pkg/Type`` line: the format of an MCAP ``ros2msg`` schema and of a ROS 1 bag
    connection's ``message_definition``.

    Args:
        store: Typestore holding the type and its dependencies (see :func:`make_typestore`).
        typename: Type name, e.g. ``foxglove_msgs/msg/ImageAnnotations``.
        ros_version: 2 for ROS 2 syntax (``builtin_interfaces/Time``), 1 for ROS 1 syntax (``time``).

    Returns:
        ``(text, md5sum)``; the md5sum is the ROS 1 message md5 for ``ros_version == 1`` and ``""`` for ROS 2.

    Raises:
        MessageError: Bad ``ros_version`` or a type unknown to ``store``.
    """
    _check_version(ros_version)
    try:
        text, md5sum = store.generate_msgdef(typename, ros_version=ros_version)
    except (TypesysError, KeyError) as err:
        raise MessageError(f"cannot generate the definition of {typename!r}: {err}") from err
    return text, (md5sum if ros_version == 1 else "")


# --------------------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------------------


def _new(store: Typestore, typename: str, **fields: Any) -> Any:
    try:
        cls = store.types[typename]
    except KeyError as err:
        raise MessageError(f"type {typename!r} is not registered in this typestore") from err
    return cls(**fields)


def _stamp(store: Typestore, stamp_ns: int) -> Any:
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise MessageError(f"negative timestamp {stamp_ns} ns")
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _new(store, "builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def _serialize(store: Typestore, message: object, typename: str, ros_version: int) -> bytes:
    try:
        if ros_version == 2:
            return bytes(store.serialize_cdr(message, typename))
        return bytes(store.serialize_ros1(message, typename))
    except Exception as err:  # rosbags raises assorted errors (struct.error, SerdeError, ...)
        raise MessageError(f"cannot serialise {typename}: {err}") from err


def _as_boxes(boxes: NDArray[Any]) -> NDArray[np.float64]:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise MessageError(f"boxes must have shape (N, 4), got {arr.shape}")
    return arr


def _as_vector(values: NDArray[Any] | Sequence[Any], n: int, name: str, dtype: type[Any]) -> NDArray[Any]:
    arr = np.asarray(values, dtype=dtype).reshape(-1)
    if arr.shape[0] != n:
        raise MessageError(f"{name} has {arr.shape[0]} entries for {n} boxes")
    return arr


def _color(store: Typestore, rgb: tuple[float, float, float], alpha: float) -> Any:
    return _new(store, "foxglove_msgs/msg/Color", r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def encode_annotations(
    store: Typestore,
    ros_version: int,
    stamp_ns: int,
    boxes: NDArray[Any],
    ids: NDArray[Any],
    coasting: NDArray[Any],
    scores: NDArray[Any],
) -> bytes:
    """Serialise one frame's tracks as a ``foxglove_msgs/msg/ImageAnnotations``.

    Each track becomes a ``LINE_LOOP`` ``PointsAnnotation`` through its four corners (top-left, top-right,
    bottom-right, bottom-left) in its palette colour (:func:`track_color`), and a ``TextAnnotation``
    ``"#<id>"`` at the box's top-left corner. Confirmed tracks are drawn with thickness 2, an opaque outline
    and a light fill; coasting tracks (predicted, not matched this frame) with thickness 1, a half-transparent
    outline, no fill, a fainter label background and the label ``"#<id> (coasting)"``. ``circles`` is empty.

    Args:
        store: Typestore from :func:`make_typestore` for ``ros_version``.
        ros_version: 2 for CDR bytes, 1 for ROS 1 bytes.
        stamp_ns: Timestamp of every annotation, in nanoseconds.
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels.
        ids: ``(N,)`` integer track ids.
        coasting: ``(N,)`` booleans, true for tracks not matched in this frame.
        scores: ``(N,)`` track scores (not drawn; validated for length so callers pass aligned arrays).

    Returns:
        The serialised message.

    Raises:
        MessageError: Bad version, misshaped inputs, negative stamp or a serialisation failure.
    """
    _check_version(ros_version)
    arr = _as_boxes(boxes)
    n = arr.shape[0]
    id_arr = _as_vector(ids, n, "ids", np.int64)
    coast_arr = _as_vector(coasting, n, "coasting", np.bool_)
    _as_vector(scores, n, "scores", np.float64)

    points: list[Any] = []
    labels: list[Any] = []
    for (x1, y1, x2, y2), track_id, is_coasting in zip(
        arr.tolist(), id_arr.tolist(), coast_arr.tolist(), strict=True
    ):
        rgb = track_color(track_id)
        corner_xy = ((x1, y1), (x2, y1), (x2, y2), (x1, y2))
        corners = [_new(store, "foxglove_msgs/msg/Point2", x=x, y=y) for x, y in corner_xy]
        outline_alpha = _OUTLINE_ALPHA_COASTING if is_coasting else _OUTLINE_ALPHA_ACTIVE
        points.append(
            _new(
                store,
                "foxglove_msgs/msg/PointsAnnotation",
                timestamp=_stamp(store, stamp_ns),
                type=POINTS_LINE_LOOP,
                points=corners,
                outline_color=_color(store, rgb, outline_alpha),
                outline_colors=[],
                fill_color=_color(store, rgb, 0.0 if is_coasting else _FILL_ALPHA_ACTIVE),
                thickness=_THICKNESS_COASTING if is_coasting else _THICKNESS_ACTIVE,
            )
        )
        labels.append(
            _new(
                store,
                "foxglove_msgs/msg/TextAnnotation",
                timestamp=_stamp(store, stamp_ns),
                position=_new(store, "foxglove_msgs/msg/Point2", x=x1, y=y1),
                text=f"#{track_id} (coasting)" if is_coasting else f"#{track_id}",
                font_size=_FONT_SIZE,
                text_color=_new(
                    store,
                    "foxglove_msgs/msg/Color",
                    r=_TEXT_RGBA[0],
                    g=_TEXT_RGBA[1],
                    b=_TEXT_RGBA[2],
                    a=_TEXT_RGBA[3],
                ),
                background_color=_color(
                    store, rgb, _BACKGROUND_ALPHA_COASTING if is_coasting else _BACKGROUND_ALPHA_ACTIVE
                ),
            )
        )
    if n == 0:
        _stamp(store, stamp_ns)  # validate the stamp even when there is nothing to draw
    message = _new(store, ANNOTATIONS_TYPE, circles=[], points=points, texts=labels)
    return _serialize(store, message, ANNOTATIONS_TYPE, ros_version)


def _header(store: Typestore, ros_version: int, stamp_ns: int, frame_id: str) -> Any:
    stamp = _stamp(store, stamp_ns)
    if ros_version == 1:
        return _new(store, "std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)
    return _new(store, "std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def _identity_pose(store: Typestore) -> Any:
    pose = _new(
        store,
        "geometry_msgs/msg/Pose",
        position=_new(store, "geometry_msgs/msg/Point", x=0.0, y=0.0, z=0.0),
        orientation=_new(store, "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return _new(
        store, "geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36, dtype=np.float64)
    )


def _empty_image(store: Typestore, header: Any) -> Any:
    return _new(
        store,
        "sensor_msgs/msg/Image",
        header=header,
        height=0,
        width=0,
        encoding="",
        is_bigendian=0,
        step=0,
        data=np.zeros(0, dtype=np.uint8),
    )


def encode_detections(
    store: Typestore,
    ros_version: int,
    stamp_ns: int,
    frame_id: str,
    boxes: NDArray[Any],
    scores: NDArray[Any],
    ids: list[str] | None = None,
    class_id: str = "grape",
) -> bytes:
    """Serialise boxes as a ``vision_msgs/msg/Detection2DArray``.

    Every ``Detection2D`` gets the array's header, a bounding box with the box centre and size (theta 0),
    and one result with ``class_id`` and the box score and an identity pose with zero covariance.

    ROS 2 (vision_msgs 4.x): the centre is ``bbox.center.position``, the class
    ``results[0].hypothesis.class_id`` and the track id ``Detection2D.id``. ROS 1 (vision_msgs 0.0.2, Noetic):
    the centre is ``bbox.center.x/y`` and the ``source_img`` an empty image. The Noetic ``Detection2D`` has
    no id field, so a numeric track id goes in the integer ``results[0].id``, where ROS 1 trackers put it;
    without ids that field is ``int(class_id)`` when ``class_id`` is numeric, else 0.

    Args:
        store: Typestore from :func:`make_typestore` for ``ros_version``.
        ros_version: 2 for CDR bytes, 1 for ROS 1 bytes.
        stamp_ns: Header timestamp in nanoseconds.
        frame_id: Header frame id (usually the camera's optical frame).
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels.
        scores: ``(N,)`` scores.
        ids: ``N`` track ids as strings, or ``None`` for empty ids.
        class_id: Class of every detection.

    Returns:
        The serialised message.

    Raises:
        MessageError: Bad version, misshaped inputs, negative stamp or a serialisation failure.
    """
    _check_version(ros_version)
    arr = _as_boxes(boxes)
    n = arr.shape[0]
    score_arr = _as_vector(scores, n, "scores", np.float64)
    track_ids = [""] * n if ids is None else [str(i) for i in ids]
    if len(track_ids) != n:
        raise MessageError(f"ids has {len(track_ids)} entries for {n} boxes")

    detections: list[Any] = []
    for (x1, y1, x2, y2), score, track_id in zip(arr.tolist(), score_arr.tolist(), track_ids, strict=True):
        cx, cy, w, h = (x1 + x2) / 2.0, (y1 + y2) / 2.0, x2 - x1, y2 - y1
        header = _header(store, ros_version, stamp_ns, frame_id)
        if ros_version == 2:
            center = _new(
                store,
                "vision_msgs/msg/Pose2D",
                position=_new(store, "vision_msgs/msg/Point2D", x=cx, y=cy),
                theta=0.0,
            )
            hypothesis = _new(store, "vision_msgs/msg/ObjectHypothesis", class_id=class_id, score=score)
            result = _new(
                store,
                "vision_msgs/msg/ObjectHypothesisWithPose",
                hypothesis=hypothesis,
                pose=_identity_pose(store),
            )
            extra: dict[str, Any] = {"id": track_id}
        else:
            center = _new(store, "geometry_msgs/msg/Pose2D", x=cx, y=cy, theta=0.0)
            if ids is not None and track_id.strip().isdigit():
                numeric = int(track_id)
            else:
                numeric = int(class_id) if class_id.strip().lstrip("+-").isdigit() else 0
            result = _new(
                store,
                "vision_msgs/msg/ObjectHypothesisWithPose",
                id=numeric,
                score=score,
                pose=_identity_pose(store),
            )
            extra = {"source_img": _empty_image(store, _header(store, ros_version, stamp_ns, frame_id))}
        bbox = _new(store, "vision_msgs/msg/BoundingBox2D", center=center, size_x=w, size_y=h)
        detections.append(
            _new(store, "vision_msgs/msg/Detection2D", header=header, results=[result], bbox=bbox, **extra)
        )
    message = _new(
        store, DETECTIONS_TYPE, header=_header(store, ros_version, stamp_ns, frame_id), detections=detections
    )
    return _serialize(store, message, DETECTIONS_TYPE, ros_version)


# --------------------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DetectionsMessage:
    """The content of one ``Detection2DArray`` that the tracker uses.

    Attributes:
        stamp_ns: Header timestamp in nanoseconds.
        frame_id: Header frame id.
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels (float64).
        scores: ``(N,)`` score of each detection's best hypothesis; 1.0 for a detection without results.
        class_ids: Class of each detection's best hypothesis as a string (ROS 1 integer ids are converted
            with ``str``); ``""`` for a detection without results.
        track_ids: Track id of each detection (``Detection2D.id`` in vision_msgs 3.x/4.x, ``tracking_id``
            in 2.x); ``""`` where the layout has none (ROS 1 Noetic) or it is unset.
    """

    stamp_ns: int
    frame_id: str
    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    class_ids: list[str]
    track_ids: list[str] = field(default_factory=list)


def _stamp_ns(header: object) -> int:
    stamp = header.stamp  # type: ignore[attr-defined]
    if hasattr(stamp, "sec"):
        sec, nanosec = stamp.sec, stamp.nanosec
    else:  # ROS 1 style objects from other libraries (genpy, mcap_ros1): secs / nsecs
        sec, nanosec = stamp.secs, stamp.nsecs
    return int(sec) * 1_000_000_000 + int(nanosec)


def _best_result(results: Sequence[object]) -> tuple[str, float]:
    best: tuple[str, float] | None = None
    for result in results:
        hypothesis = getattr(result, "hypothesis", None)
        if hypothesis is not None:  # vision_msgs 3.x / 4.x
            class_id, score = hypothesis.class_id, hypothesis.score
        else:  # ROS 1 (int64 id) and ROS 2 2.x (string id)
            class_id, score = result.id, result.score  # type: ignore[attr-defined]
        candidate = (str(class_id), float(score))
        if best is None or candidate[1] > best[1]:
            best = candidate
    return best if best is not None else ("", 1.0)


def _center(bbox: object) -> tuple[float, float]:
    center = bbox.center  # type: ignore[attr-defined]
    position = getattr(center, "position", None)
    if position is not None:  # vision_msgs 4.x: vision_msgs/Pose2D
        return float(position.x), float(position.y)
    return float(center.x), float(center.y)  # geometry_msgs/Pose2D


def decode_detections(msg: object) -> DetectionsMessage:
    """Read a deserialised ``vision_msgs/msg/Detection2DArray`` of any released layout.

    Works by duck typing on the rosbags dataclasses (or any object with the same attributes) of ROS 2
    vision_msgs 4.x (``bbox.center.position.x``), 3.x and 2.x (``bbox.center.x``), and ROS 1 Noetic
    (``results[i].id`` an integer). Each detection takes its best-scoring hypothesis.

    Args:
        msg: The deserialised message.

    Returns:
        The stamp, frame id, boxes (xyxy), scores, class ids and track ids.

    Raises:
        MessageError: ``msg`` does not look like a ``Detection2DArray``.
    """
    try:
        header = msg.header  # type: ignore[attr-defined]
        detections = list(msg.detections)  # type: ignore[attr-defined]
        stamp_ns = _stamp_ns(header)
        frame_id = str(header.frame_id)
        boxes = np.zeros((len(detections), 4), dtype=np.float64)
        scores = np.ones(len(detections), dtype=np.float64)
        class_ids: list[str] = []
        track_ids: list[str] = []
        for i, det in enumerate(detections):
            cx, cy = _center(det.bbox)
            w, h = float(det.bbox.size_x), float(det.bbox.size_y)
            boxes[i] = (cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0)
            class_id, scores[i] = _best_result(list(det.results))
            class_ids.append(class_id)
            track_id = getattr(det, "id", None)
            if track_id is None:
                track_id = getattr(det, "tracking_id", "")
            track_ids.append(str(track_id))
    except (AttributeError, TypeError, ValueError) as err:
        kind = getattr(msg, "__msgtype__", type(msg).__name__)
        raise MessageError(f"not a vision_msgs/msg/Detection2DArray-like message ({kind}): {err}") from err
    return DetectionsMessage(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        boxes=boxes,
        scores=scores,
        class_ids=class_ids,
        track_ids=track_ids,
    )
