"""Deserialising a recording's messages with rosbags' type stores and the definitions the file carries."""

from __future__ import annotations

import json
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError
from agrisort_logs.recording.model import TopicInfo
from agrisort_logs.rosmsgs import FOXGLOVE_MSGS_ROS1, FOXGLOVE_MSGS_ROS2, VISION_MSGS_ROS1, VISION_MSGS_ROS2

__all__ = ["MessageDecoder"]


class MessageDecoder:
    """Turns raw messages of one recording into rosbags message objects.

    Types come first from the definition embedded in the recording (MCAP schema, ROS 1 connection header,
    ``message_definitions`` table), then from the ROS 2 Humble or ROS 1 Noetic store, then from the
    released foxglove_msgs and vision_msgs definitions this package carries. Protobuf messages are
    returned as bytes and JSON ones as dicts, for the Foxglove image types to read.

    Args:
        ros_version: 1 or 2.
    """

    def __init__(self, ros_version: int) -> None:
        self.ros_version = ros_version
        self.store: Typestore = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
        self._ready: dict[int, str] = {}

    def _register_text(self, text: str, msgtype: str, idl: bool) -> None:
        types = get_types_from_idl(text) if idl else get_types_from_msg(text, msgtype)
        self.store.register({k: v for k, v in types.items() if k not in self.store.fielddefs})

    def _prepare(self, topic: TopicInfo) -> str:
        msgtype = topic.msgtype
        if msgtype in self.store.fielddefs:
            return msgtype
        text = topic.definition.decode("utf-8", errors="replace")
        try:
            if text.strip() and topic.schema_encoding in ("ros2msg", "ros1msg", "ros2idl", ""):
                self._register_text(text, msgtype, topic.schema_encoding == "ros2idl")
            if msgtype not in self.store.fielddefs:
                pkgs = (
                    (FOXGLOVE_MSGS_ROS1, VISION_MSGS_ROS1)
                    if self.ros_version == 1
                    else (FOXGLOVE_MSGS_ROS2, VISION_MSGS_ROS2)
                )
                for defs in pkgs:
                    for name, body in defs.items():
                        if name not in self.store.fielddefs:
                            self._register_text(body, name, False)
        except Exception as err:  # rosbags raises several parser/typesys errors on bad definitions
            raise MessageError(
                f"topic {topic.topic}: cannot use the definition of {msgtype} ({err})"
            ) from err
        if msgtype not in self.store.fielddefs:
            raise MessageError(f"topic {topic.topic}: no message definition for {msgtype}")
        return msgtype

    def decode(self, topic: TopicInfo, data: bytes) -> Any:
        """Deserialise one message of ``topic``.

        Raises:
            MessageError: No definition for the type, or bytes that do not match it.
        """
        if topic.encoding == "protobuf":
            return data
        if topic.encoding == "json":
            try:
                return json.loads(data)
            except (ValueError, UnicodeDecodeError) as err:
                raise MessageError(f"topic {topic.topic}: message is not valid JSON ({err})") from err
        typename = self._ready.get(topic.id)
        if typename is None:
            typename = self._ready[topic.id] = self._prepare(topic)
        try:
            if topic.encoding == "ros1":
                return self.store.deserialize_ros1(data, typename)
            if topic.encoding in ("cdr", "cdr2"):
                return self.store.deserialize_cdr(data, typename)
        except Exception as err:  # the generated deserialisers raise struct/index/unicode errors
            raise MessageError(f"topic {topic.topic}: message does not match {typename} ({err})") from err
        raise MessageError(f"topic {topic.topic}: message encoding {topic.encoding!r} is not supported")
