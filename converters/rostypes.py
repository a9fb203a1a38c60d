"""The message types of a recording being converted: the definition each topic is read and written with.

A topic's type comes from the definition the recording carries (MCAP schema, ROS 1 connection header,
``message_definitions`` table), else from rosbags' ROS 1 Noetic or ROS 2 Humble store with the released
foxglove_msgs and vision_msgs (:func:`agrisort_logs.rosmsgs.make_typestore`). The first message of the
topic decides between the two when both exist: the first definition its bytes fit is used (a recording
whose carried definitions are placeholders is read with the standard ones). Each definition is held in two
type stores, one with the ROS 2 ``std_msgs/Header`` and one with the ROS 1 Header (``seq``), so that
rosbags' byte-level converters (:meth:`Typestore.ros1_to_cdr`, :meth:`Typestore.cdr_to_ros1`, which drop
and add ``seq``) and its definition generator serve both directions.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.recording import TopicInfo
from agrisort_logs.rosmsgs import make_typestore
from converters.errors import RecordingConversionError

__all__ = ["ROS_ENCODINGS", "TopicTypes", "TypeResolver"]

ROS_ENCODINGS = ("cdr", "ros1")
"""Message encodings whose messages a conversion can translate (others are copied or left out)."""

_HEADER = "std_msgs/msg/Header"
_BUILTIN = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")  # in every store already


_SERVICE_EVENT = re.compile(r"^([^/]+)/srv/(\w+)_Event$")
_EVENT_INFO = "service_msgs/msg/ServiceEventInfo"


def _service_event(text: str, msgtype: str) -> dict[str, Any]:
    """The types of a ROS 2 service-event topic, from the service's text that rosbag2 records as its schema.

    rosbag2 (Jazzy and later) stores ``request --- response``; the event message itself is the service's
    ``ServiceEventInfo info``, ``<Service>_Request[<=1] request`` and ``<Service>_Response[<=1] response``.
    """
    m = _SERVICE_EVENT.match(msgtype)
    assert m is not None
    pkg, name = m.groups()
    lines = text.splitlines()
    cut = next(k for k, line in enumerate(lines) if line.strip() == "---")  # StopIteration: not a service
    types: dict[str, Any] = {}
    parts = {}
    for part, body in (("Request", lines[:cut]), ("Response", lines[cut + 1 :])):
        parts[part] = (
            f"{pkg}/msg/{name}_{part}"  # named as messages: rosbags writes definitions of those only
        )
        types.update(get_types_from_msg("\n".join(body) + "\n", parts[part]))
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    types.update(get_types_from_msg(jazzy.generate_msgdef(_EVENT_INFO, ros_version=2)[0], _EVENT_INFO))
    types[msgtype] = (
        [],
        [
            ("info", (Nodetype.NAME, _EVENT_INFO)),
            ("request", (Nodetype.SEQUENCE, ((Nodetype.NAME, parts["Request"]), 1))),
            ("response", (Nodetype.SEQUENCE, ((Nodetype.NAME, parts["Response"]), 1))),
        ],
    )
    return types


@dataclass(frozen=True)
class TopicTypes:
    """One definition of a topic's type, in a store of each ROS version.

    Attributes:
        msgtype: The type (``pkg/msg/Type``).
        origin: ``"recording"`` (the definition the recording carries) or ``"standard"`` (rosbags' store).
        cdr: A store holding the type with the ROS 2 Header.
        ros1: A store holding the type with the ROS 1 Header.
    """

    msgtype: str
    origin: str
    cdr: Typestore
    ros1: Typestore

    def translate(self, data: bytes, src: str, dst: str) -> bytes:
        """One message's bytes in the encoding ``dst`` (``cdr`` or ``ros1``), from ``src``.

        Raises:
            Exception: rosbags' errors when the bytes do not fit the definition (SerdeError and others).
        """
        if src == dst:
            return data
        if src == "ros1":
            return bytes(self.cdr.ros1_to_cdr(data, self.msgtype))
        return bytes(self.cdr.cdr_to_ros1(data, self.msgtype))

    def check(self, data: bytes, src: str) -> None:
        """Deserialise one message to check that its bytes fit this definition.

        Raises:
            Exception: rosbags' errors when they do not.
        """
        if src == "ros1":
            self.ros1.deserialize_ros1(data, self.msgtype)
        else:
            self.cdr.deserialize_cdr(data, self.msgtype)

    def definition(self, ros_version: int) -> tuple[str, str]:
        """The full definition text in the syntax of ``ros_version``, and the ROS 1 md5sum ("" for ROS 2)."""
        store = self.ros1 if ros_version == 1 else self.cdr
        text, md5 = store.generate_msgdef(self.msgtype, ros_version=ros_version)
        return text, (md5 if ros_version == 1 else "")


class TypeResolver:
    """Finds the definitions of a recording's topics.

    Args:
        ros_version: The recording's ROS version (1 or 2): the syntax of its carried definitions, and the
            standard store consulted.
    """

    def __init__(self, ros_version: int) -> None:
        self.ros_version = ros_version
        self._standard: Typestore | None = None
        self._headers = {
            2: get_typestore(Stores.ROS2_HUMBLE).fielddefs[_HEADER],
            1: get_typestore(Stores.ROS1_NOETIC).fielddefs[_HEADER],
        }

    @property
    def standard(self) -> Typestore:
        """The Noetic or Humble store of rosbags with foxglove_msgs and vision_msgs (built on first use)."""
        if self._standard is None:
            self._standard = make_typestore(self.ros_version)
        return self._standard

    def _carried(self, info: TopicInfo) -> dict[str, Any] | None:
        text = info.definition.decode("utf-8", errors="replace")
        if not text.strip() or info.schema_encoding not in ("ros1msg", "ros2msg", "ros2idl", ""):
            return None
        try:
            if info.schema_encoding == "ros2idl":
                types = dict(get_types_from_idl(text))
            elif _SERVICE_EVENT.match(info.msgtype):
                types = _service_event(text, info.msgtype)
            else:
                types = dict(get_types_from_msg(text, info.msgtype))
        except Exception:  # rosbags' parsers raise several error types on a bad definition
            return None
        return types if info.msgtype in types else None

    def _standard_types(self, msgtype: str) -> dict[str, Any] | None:
        store = self.standard
        if msgtype not in store.fielddefs:
            return None
        text, _ = store.generate_msgdef(msgtype, ros_version=self.ros_version)
        return dict(get_types_from_msg(text, msgtype))

    def _stores(self, msgtype: str, origin: str, types: dict[str, Any]) -> TopicTypes | None:
        plain = {k: v for k, v in types.items() if k not in _BUILTIN}
        stores = []
        for version in (2, 1):
            store = get_typestore(Stores.EMPTY)
            with_header = dict(plain)
            if _HEADER in with_header:
                with_header[_HEADER] = self._headers[version]
            try:
                store.register(with_header)
                store.generate_msgdef(msgtype, ros_version=version)  # every dependency is there
            except Exception:  # a definition that does not register (a missing or clashing type)
                return None
            stores.append(store)
        return TopicTypes(msgtype, origin, stores[0], stores[1])

    def candidates(self, info: TopicInfo) -> list[TopicTypes]:
        """The definitions the topic may be read with, the recording's own first.

        Raises:
            RecordingConversionError: Neither the recording nor the standard store defines the type.
        """
        found: list[TopicTypes] = []
        for origin in ("recording", "standard"):
            types = self._carried(info) if origin == "recording" else self._standard_types(info.msgtype)
            tt = self._stores(info.msgtype, origin, types) if types is not None else None
            if tt is not None:
                found.append(tt)
        if not found:
            raise RecordingConversionError(
                f"topic {info.topic}: no usable definition of {info.msgtype} in the recording nor in "
                "rosbags' standard types; leave the topic out (--exclude-topic) or record its definition"
            )
        return found

    def choose(
        self, info: TopicInfo, first: bytes | None, check: Callable[[TopicTypes, bytes], object]
    ) -> TopicTypes:
        """The first candidate that ``check`` accepts the topic's first message with.

        Args:
            info: The topic.
            first: Its first message's bytes, or None for a topic without messages (the first candidate).
            check: Raises when a candidate cannot read the message (translate or deserialise it).

        Raises:
            RecordingConversionError: No definition fits the first message.
        """
        options = self.candidates(info)
        if first is None:
            return options[0]
        problems = []
        for tt in options:
            try:
                check(tt, first)
            except Exception as err:  # rosbags' serialisers raise struct, index and Serde errors
                problems.append(f"{tt.origin}: {' '.join(str(err).split())}")
                continue
            return tt
        raise RecordingConversionError(
            f"topic {info.topic}: its first message does not fit any definition of {info.msgtype} "
            f"({'; '.join(problems)}); the recording may be damaged, or leave the topic out (--exclude-topic)"
        )
