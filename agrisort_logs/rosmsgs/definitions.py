"""ROS message definitions that agrisort-logs carries, and the typestore they are registered in.

The tracker writes its tracks back into recordings as ``foxglove_msgs/msg/ImageAnnotations`` (drawn by
Foxglove on top of the image) and ``vision_msgs/msg/Detection2DArray`` (machine-readable). Neither package
is in rosbags' bundled stores, so this module carries their released ``.msg`` definitions (comments dropped,
fields copied in their released order) and registers them in a fresh rosbags typestore per call:

* ``foxglove_msgs`` from github.com/foxglove/schemas (package ``ros_foxglove_msgs``), in its ROS 2 flavour
  (``builtin_interfaces/Time timestamp``) and its ROS 1 flavour (``time timestamp``).
* ``vision_msgs`` 4.x as released for ROS 2 Humble (``bbox.center.position.x``, ``results[i].hypothesis``,
  ``Detection2D.id``) and 0.0.2 as released for ROS 1 Noetic (``bbox.center.x`` on a ``geometry_msgs/Pose2D``,
  ``results[i].id`` an ``int64``, a ``source_img`` field, and no track id field).
"""

from __future__ import annotations

import types
from collections.abc import Mapping
from typing import Any

from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError

__all__ = [
    "ANNOTATIONS_TYPE",
    "DETECTIONS_TYPE",
    "FOXGLOVE_MSGS_ROS1",
    "FOXGLOVE_MSGS_ROS2",
    "VISION_MSGS_ROS1",
    "VISION_MSGS_ROS2",
    "check_version",
    "make_typestore",
    "message_definition",
]

ANNOTATIONS_TYPE = "foxglove_msgs/msg/ImageAnnotations"
"""Type name of the annotation messages written for Foxglove's image panel."""

DETECTIONS_TYPE = "vision_msgs/msg/Detection2DArray"
"""Type name of the detection / track messages read and written."""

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
# Typestore and definitions
# --------------------------------------------------------------------------------------------------------


def check_version(ros_version: int) -> None:
    """Check that ``ros_version`` is 1 or 2.

    Raises:
        MessageError: It is not (``True`` and ``False`` are not versions either).
    """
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
    check_version(ros_version)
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
    check_version(ros_version)
    try:
        text, md5sum = store.generate_msgdef(typename, ros_version=ros_version)
    except (TypesysError, KeyError) as err:
        raise MessageError(f"cannot generate the definition of {typename!r}: {err}") from err
    return text, (md5sum if ros_version == 1 else "")
