"""ROS 1 bags with an intact index, read with ``rosbags``' ROS 1 reader."""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator
from pathlib import Path

from rosbags.interfaces import Connection, ConnectionExtRosbag1
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import ReaderError as Ros1ReaderError

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.model import Damage, RawMessage, Recording, TopicInfo, normalise_type

__all__ = ["Ros1BagRecording"]


_READER_ERRORS = (Ros1ReaderError, OSError, ValueError, KeyError, struct.error, AssertionError)
"""What rosbags' ROS 1 reader raises on a damaged bag: its own error, and on a damaged index record a
``struct.error`` or its own ``assert`` of a record's size."""


def _topic(conn: Connection) -> TopicInfo:
    meta: dict[str, str] = {}
    if isinstance(conn.ext, ConnectionExtRosbag1):
        if conn.ext.callerid is not None:
            meta["callerid"] = conn.ext.callerid
        if conn.ext.latching is not None:
            meta["latching"] = str(conn.ext.latching)
    return TopicInfo(
        id=conn.id,
        topic=conn.topic,
        msgtype=normalise_type(conn.msgtype),
        schema_name=conn.msgtype.replace("/msg/", "/"),
        encoding="ros1",
        schema_encoding="ros1msg" if conn.msgdef.data else "",
        definition=conn.msgdef.data.encode(),
        md5=conn.digest,
        count=conn.msgcount,
        metadata=meta,
    )


class Ros1BagRecording(Recording):
    """An indexed ROS 1 ``.bag``, through ``rosbags``' ROS 1 reader.

    A bag without an index (cut off mid-write) is read by
    :class:`~agrisort_logs.recording.ros1scan.Ros1ScanRecording` instead.

    Args:
        path: The bag.

    Raises:
        RecordingError: The bag cannot be opened (unindexed, damaged...).
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.kind = "ros1"
        self.ros_version = 1
        try:
            self._reader = Ros1Reader(path)
            self._reader.open()
        except _READER_ERRORS as err:
            hint = (
                "the bag has no index (cut off mid-write?): run `rosbag reindex` on a copy"
                if "reindex" in str(err)
                else "check that it is a complete, readable bag"
            )
            raise RecordingError(f"{path}: cannot read the bag ({err}); {hint}") from err
        self._topics = {c.id: _topic(c) for c in self._reader.connections}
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
        return start, max(start, end - 1)  # the reader's end time is one past the last message

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in time order; a damaged part ends the stream with a :class:`Damage` noted."""
        conns = [] if topic_ids is None else [self._conns[i] for i in sorted(topic_ids) if i in self._conns]
        if topic_ids is not None and not conns:
            return
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                yield RawMessage(conn.id, int(stamp), int(stamp), 0, bytes(data))
        except _READER_ERRORS as err:
            self.damage.append(Damage(-1, f"reading stopped at a damaged part: {err}", False))

    def close(self) -> None:
        """Close the bag."""
        with contextlib.suppress(Ros1ReaderError, OSError):
            self._reader.close()
