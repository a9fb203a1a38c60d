"""ROS messages agrisort-logs reads and writes: definitions, track annotations, detections.

* :mod:`~agrisort_logs.rosmsgs.definitions`: the released ``foxglove_msgs`` and ``vision_msgs`` ``.msg``
  texts, the typestore they are registered in, and full definitions for the outputs' schemas.
* :mod:`~agrisort_logs.rosmsgs.annotations`: tracks as ``foxglove_msgs/msg/ImageAnnotations``.
* :mod:`~agrisort_logs.rosmsgs.detections`: ``vision_msgs/msg/Detection2DArray`` encoded and decoded.
* :mod:`~agrisort_logs.rosmsgs.count`: a frame's number of tracks as ``std_msgs/msg/UInt32``.
"""

from agrisort_logs.rosmsgs.annotations import POINTS_LINE_LOOP, TRACK_PALETTE, encode_annotations, track_color
from agrisort_logs.rosmsgs.count import TRACK_COUNT_TYPE, encode_track_count
from agrisort_logs.rosmsgs.definitions import (
    ANNOTATIONS_TYPE,
    DETECTIONS_TYPE,
    FOXGLOVE_MSGS_ROS1,
    FOXGLOVE_MSGS_ROS2,
    VISION_MSGS_ROS1,
    VISION_MSGS_ROS2,
    make_typestore,
    message_definition,
)
from agrisort_logs.rosmsgs.detections import DetectionsMessage, decode_detections, encode_detections

__all__ = [
    "ANNOTATIONS_TYPE",
    "DETECTIONS_TYPE",
    "FOXGLOVE_MSGS_ROS1",
    "FOXGLOVE_MSGS_ROS2",
    "POINTS_LINE_LOOP",
    "TRACK_COUNT_TYPE",
    "TRACK_PALETTE",
    "VISION_MSGS_ROS1",
    "VISION_MSGS_ROS2",
    "DetectionsMessage",
    "decode_detections",
    "encode_annotations",
    "encode_detections",
    "encode_track_count",
    "make_typestore",
    "message_definition",
    "track_color",
]
