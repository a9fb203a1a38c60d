"""ROS 1 bags, read with ``rosbags``."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection, ConnectionExtRosbag1
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.rosbag2.errors import ReaderError as Ros2ReaderError

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.model import Damage, RawMessage, Recording, TopicInfo, normalise_type

__all__ = ["RosbagsRecording"]


def _topic(conn: Connection, ros_version: int) -> TopicInfo:
    meta: dict[str, str] = {}
    if isinstance(conn.ext, ConnectionExtRosbag1):
        if conn.ext.callerid is not None:
            meta["callerid"] = conn.ext.callerid
        if conn.ext.latching is not None:
            meta["latching"] = str(conn.ext.latching)
        encoding, schema_encoding = "ros1", "ros1msg"
    else:
        encoding = conn.ext.serialization_format
        schema_encoding = "ros2msg" if conn.msgdef.format.name == "MSG" else "ros2idl"
    if not conn.msgdef.data:
        schema_encoding = ""
    return TopicInfo(
        id=conn.id,
        topic=conn.topic,
        msgtype=normalise_type(conn.msgtype),
        schema_name=conn.msgtype if ros_version == 2 else conn.msgtype.replace("/msg/", "/"),
        encoding=encoding,
        schema_encoding=schema_encoding,
        definition=conn.msgdef.data.encode(),
        md5=conn.digest if ros_version == 1 else "",
        count=conn.msgcount,
        metadata=meta,
    )


class RosbagsRecording(Recording):
    """A ROS 1 ``.bag`` or a ROS 2 SQLite bag (folder or ``.db3`` file), through ``rosbags``' readers.

    Args:
        path: The recording.
        kind: ``ros1`` or ``ros2-db3``.

    Raises:
        RecordingError: The bag cannot be opened (unindexed, damaged, unknown storage...).
    """

    def __init__(self, path: Path, kind: str) -> None:
        super().__init__()
        self.path = path
        self.kind = kind
        self.ros_version = 1 if kind == "ros1" else 2
        self._reader: Any
        try:
            self._reader = Ros1Reader(path) if kind == "ros1" else Ros2Reader(path)
            self._reader.open()
        except (Ros1ReaderError, Ros2ReaderError, OSError, ValueError, KeyError) as err:
            hint = (
                "the bag has no index (cut off mid-write?): run `rosbag reindex` on a copy"
                if "reindex" in str(err)
                else "check that it is a complete, readable bag"
            )
            raise RecordingError(f"{path}: cannot read the bag ({err}); {hint}") from err
        self._topics = {c.id: _topic(c, self.ros_version) for c in self._reader.connections}
        self._conns = {c.id: c for c in self._reader.connections}

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The topics (connections), by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message time in nanoseconds."""
        if not any((t.count or 0) for t in self._topics.values()):
            return None
        start, end = int(self._reader.start_time), int(self._reader.end_time)
        return start, max(start, end - 1) if self.kind == "ros1" else end

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in time order; a damaged part ends the stream with a :class:`Damage` noted."""
        conns = [] if topic_ids is None else [self._conns[i] for i in sorted(topic_ids) if i in self._conns]
        if topic_ids is not None and not conns:
            return
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                yield RawMessage(conn.id, int(stamp), int(stamp), 0, bytes(data))
        except (Ros1ReaderError, Ros2ReaderError, OSError, ValueError, KeyError) as err:
            self.damage.append(Damage(-1, f"reading stopped at a damaged part: {err}", False))

    def close(self) -> None:
        """Close the bag."""
        with contextlib.suppress(Ros1ReaderError, Ros2ReaderError, OSError):
            self._reader.close()
