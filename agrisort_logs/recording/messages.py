"""Deserialising a recording's messages with rosbags' type stores and the definitions the file carries."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError
from agrisort_logs.recording.model import TopicInfo
from agrisort_logs.rosmsgs.cdrread import read_detections
from agrisort_logs.rosmsgs.cdrwrite import fits
from agrisort_logs.rosmsgs.definitions import (
    DETECTIONS_TYPE,
    FOXGLOVE_MSGS_ROS1,
    FOXGLOVE_MSGS_ROS2,
    VISION_MSGS_ROS1,
    VISION_MSGS_ROS2,
)
from agrisort_logs.rosmsgs.detections import DetectionsMessage, decode_detections

__all__ = ["MessageDecoder"]


def _frozen(value: Any) -> Any:
    """A field definition with its lists made tuples, so that two parses of one definition compare equal."""
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    return value


class MessageDecoder:
    """Turns raw messages of one recording into rosbags message objects.

    Types come first from the definition embedded in the recording (MCAP schema, ROS 1 connection header,
    ``message_definitions`` table), then from the ROS 2 Humble or ROS 1 Noetic store, then from the
    released foxglove_msgs and vision_msgs definitions this package carries. Protobuf messages are
    returned as bytes and JSON ones as dicts, for the Foxglove image types to read.

    The decoder registers the recording's types in ``store``, so one store serves a whole run: the
    inputs' types and the types the run writes (:func:`agrisort_logs.rosmsgs.make_typestore` registers
    those). Where the recording embeds a different definition under the name of one of the written types
    (vision_msgs 3.x from ROS 2 Foxy, say), that topic alone is read with a store of its own.

    Args:
        ros_version: 1 or 2.
        store: The run's type store (default: a new ROS 2 Humble or ROS 1 Noetic store).
    """

    def __init__(self, ros_version: int, store: Typestore | None = None) -> None:
        self.ros_version = ros_version
        base = Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE
        self._base = base
        self.store: Typestore = store if store is not None else get_typestore(base)
        self._carried = {name for defs in self._packages() for name in defs}
        self._ready: dict[int, tuple[Typestore, str]] = {}
        self._direct: dict[int, bool] = {}  # topic id -> its detections are read straight from CDR

    def _packages(self) -> tuple[Mapping[str, str], Mapping[str, str]]:
        if self.ros_version == 1:
            return FOXGLOVE_MSGS_ROS1, VISION_MSGS_ROS1
        return FOXGLOVE_MSGS_ROS2, VISION_MSGS_ROS2

    @staticmethod
    def _parse(text: str, msgtype: str, idl: bool) -> dict[str, Any]:
        return dict(get_types_from_idl(text) if idl else get_types_from_msg(text, msgtype))

    @staticmethod
    def _register(store: Typestore, types: dict[str, Any]) -> None:
        store.register({k: v for k, v in types.items() if k not in store.fielddefs})

    def _store_for(self, embedded: dict[str, Any]) -> Typestore:
        """The run's store, or a new one where the file redefines a type of ours differently."""
        for name, fields in embedded.items():
            if (
                name in self._carried
                and name in self.store.fielddefs
                and _frozen(fields) != _frozen(self.store.fielddefs[name])
            ):
                return get_typestore(self._base)
        return self.store

    def _prepare(self, topic: TopicInfo) -> tuple[Typestore, str]:
        msgtype = topic.msgtype
        text = topic.definition.decode("utf-8", errors="replace")
        embeds = bool(text.strip()) and topic.schema_encoding in ("ros2msg", "ros1msg", "ros2idl", "")
        if msgtype in self.store.fielddefs and not (embeds and msgtype in self._carried):
            return self.store, msgtype
        try:
            embedded = self._parse(text, msgtype, topic.schema_encoding == "ros2idl") if embeds else {}
            store = self._store_for(embedded)
            self._register(store, embedded)
            if msgtype not in store.fielddefs:
                for defs in self._packages():
                    for name, body in defs.items():
                        if name not in store.fielddefs:
                            self._register(store, self._parse(body, name, False))
        except Exception as err:  # rosbags raises several parser/typesys errors on bad definitions
            raise MessageError(
                f"topic {topic.topic}: cannot use the definition of {msgtype} ({err})"
            ) from err
        if msgtype not in store.fielddefs:
            raise MessageError(f"topic {topic.topic}: no message definition for {msgtype}")
        return store, msgtype

    def detections(self, topic: TopicInfo, data: bytes) -> DetectionsMessage:
        """Read one ``Detection2DArray`` message of ``topic`` (as :meth:`decode`, then ``decode_detections``).

        A little-endian CDR message of the vision_msgs 4.x layout is read straight from its bytes
        (:func:`~agrisort_logs.rosmsgs.cdrread.read_detections`); anything else, and anything that reader
        does not take, goes through rosbags as before.

        Raises:
            MessageError: No definition for the type, bytes that do not match it, or not a
                Detection2DArray.
        """
        direct = self._direct.get(topic.id)
        if direct is None:
            store, typename = self._prepared(topic)
            direct = self._direct[topic.id] = topic.encoding == "cdr" and (
                typename == DETECTIONS_TYPE and fits(store, typename)
            )
        if direct:
            fast = read_detections(data, self._prepared(topic)[0].max_sequence_length)
            if fast is not None:
                return fast
        return decode_detections(self.decode(topic, data))

    def _prepared(self, topic: TopicInfo) -> tuple[Typestore, str]:
        """The store and type name that ``topic`` is read with (found on its first message)."""
        ready = self._ready.get(topic.id)
        if ready is None:
            ready = self._ready[topic.id] = self._prepare(topic)
        return ready

    def decode(self, topic: TopicInfo, data: bytes) -> Any:
        """Deserialise one message of ``topic``.

        A CDR message's arrays (an image's pixels, a compressed image's bytes) are read-only views of
        ``data``, not copies.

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
        store, typename = self._prepared(topic)
        try:
            if topic.encoding == "ros1":
                return store.deserialize_ros1(data, typename)
            if topic.encoding in ("cdr", "cdr2"):
                # over a view: the arrays it gives (an image's pixels) are views of ``data``, not copies
                return store.deserialize_cdr(memoryview(data), typename)
        except Exception as err:  # the generated deserialisers raise struct/index/unicode errors
            raise MessageError(f"topic {topic.topic}: message does not match {typename} ({err})") from err
        raise MessageError(f"topic {topic.topic}: message encoding {topic.encoding!r} is not supported")
