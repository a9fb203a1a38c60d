"""Recording writers: input topics copied byte for byte, new topics added, the file whole or not at all.

``annotated.mcap`` (MCAP and ROS 2 inputs) is written by :class:`~agrisort_logs.write.mcapfile.McapFile`
(the layout of ``mcap``'s own writer, its record classes) in the input's profile (ros2, or ros1 for a ROS 1
MCAP), every channel cdr/ros2msg (or ros1/ros1msg), so that rosbags, ROS 2 tools and Foxglove read it;
``process`` copies the input's chunks that nothing changes whole, as read. ``annotated.bag`` (ROS 1
inputs) is written with ``rosbags``' ROS 1 writer. The converters write their recordings with the same
classes (and :class:`Rosbag2Writer` for ROS 2 bag folders). Every writer writes under a temporary name and
renames it in :meth:`RecordingWriter.commit`.
"""

from __future__ import annotations

import contextlib
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, BinaryIO

from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.typesys.store import Typestore

from agrisort_logs import __version__
from agrisort_logs.errors import MessageError, OutputError
from agrisort_logs.files import temp_beside
from agrisort_logs.recording.model import Attachment, RawMessage, TopicInfo
from agrisort_logs.rosmsgs import message_definition
from agrisort_logs.write.mcapfile import McapFile

__all__ = ["AnnotatedWriter", "BagWriter", "McapWriter", "RecordingWriter"]


class RecordingWriter(ABC):
    """Writes a recording of new topics; the file appears whole at :meth:`commit`, or not at all.

    Args:
        path: The final path.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tmp = self._temp()
        self.messages = 0

    def _temp(self) -> Path:
        """The temporary path written until :meth:`commit` (a hidden file beside ``path``)."""
        return temp_beside(self.path)

    @abstractmethod
    def add_output_topic(self, topic: str, msgtype: str, store: Typestore) -> int:
        """Register a new topic with its definition from ``store``; returns the id to write it with."""

    @abstractmethod
    def write(self, out_id: int, log_time: int, data: bytes, sequence: int = 0) -> None:
        """Write one message of a new topic (``sequence``: the MCAP sequence number, where kept)."""

    @abstractmethod
    def _close(self) -> None: ...

    def commit(self) -> None:
        """Finish the file and move it to its final name.

        Raises:
            OutputError: The file cannot be finished or renamed.
        """
        try:
            self._close()
            os.replace(self.tmp, self.path)
        except (OSError, Ros1WriterError) as err:
            self.abort()
            raise OutputError(f"{self.path}: cannot write ({err}); check free space and permissions") from err

    def abort(self) -> None:
        """Drop the partial file."""
        with contextlib.suppress(Exception):  # the file is being thrown away
            self._close()
        self.tmp.unlink(missing_ok=True)


class AnnotatedWriter(RecordingWriter):
    """Writes the annotated copy of a recording: input topics copied as they are, output topics added."""

    @abstractmethod
    def add_input_topic(self, info: TopicInfo, store: Typestore) -> None:
        """Register an input topic for copying."""

    @abstractmethod
    def copy(self, msg: RawMessage) -> None:
        """Copy one input message as it is."""

    def add_attachment(self, att: Attachment) -> None:
        """Copy an attachment (MCAP only)."""

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Copy a metadata record (MCAP only)."""


class McapWriter(AnnotatedWriter):
    """An MCAP file (``annotated.mcap``, or a converter's recording).

    With ``whole_chunks``, an input chunk that a reader offers whole (:attr:`RawMessage.chunk`) is written
    as it was read when its first message is copied, and its other messages are then counted, not written
    again: the caller must copy every message of such a chunk, as ``process`` does. The input topics then
    keep their channel ids (which the chunks' messages name), the new topics take ids after them.

    Args:
        path: Final path.
        profile: ``ros2`` or ``ros1``.
        compression: Chunk compression, ``zstd``, ``lz4`` or "" (the input's, usually).
        chunk_size: Chunk size in bytes.
        whole_chunks: Copy whole the input chunks that can be.
    """

    def __init__(
        self,
        path: Path,
        profile: str = "ros2",
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        whole_chunks: bool = False,
    ) -> None:
        super().__init__(path)
        self.profile = profile
        self.ros_version = 1 if profile == "ros1" else 2
        self._fh: BinaryIO = self.tmp.open("wb")
        self._file = McapFile(
            self._fh,
            profile=profile,
            library=f"agrisort-logs {__version__}",
            compression=compression if compression in ("", "zstd", "lz4") else "zstd",
            chunk_size=chunk_size,
        )
        self._whole_chunks = whole_chunks
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[int, int] = {}  # input topic id -> channel id
        self._used: set[int] = set()  # channel ids given out
        self._chunks_left: dict[int, int] = {}  # chunk key -> its messages still to be copied
        self.whole_chunks_copied = 0
        self._closed = False

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._schemas[key] = len(self._schemas) + 1
            self._file.add_schema(sid, name, encoding, data)
        return sid

    def _channel(
        self, wanted: int | None, topic: str, encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """Register a channel, with the id ``wanted`` where it is free (else the lowest id above all)."""
        if wanted is None or not 0 <= wanted <= 0xFFFF or wanted in self._used:
            wanted = max(self._used, default=0) + 1
            if wanted > 0xFFFF:
                wanted = min(set(range(0x10000)) - self._used)
        self._used.add(wanted)
        self._file.add_channel(wanted, topic, encoding, schema_id, metadata)
        return wanted

    def add_input_topic(self, info: TopicInfo, store: Typestore) -> None:
        """Register an input channel with its schema (one generated from the type store for a db3 topic)."""
        encoding, data = info.schema_encoding, info.definition
        if not encoding and not data and info.encoding in ("cdr", "ros1") and info.msgtype in store.fielddefs:
            text, _ = message_definition(store, info.msgtype, self.ros_version)
            encoding, data = ("ros1msg" if self.ros_version == 1 else "ros2msg"), text.encode()
        elif not encoding:
            encoding = "ros1msg" if info.encoding == "ros1" else "ros2msg"
        name = info.schema_name or info.msgtype
        sid = self._schema(name, encoding, data) if name else 0
        self._channels[info.id] = self._channel(
            info.id if self._whole_chunks else None, info.topic, info.encoding, sid, dict(info.metadata)
        )

    def copy(self, msg: RawMessage) -> None:
        """Copy one message with its times and sequence (with its whole chunk, where that can be)."""
        self.messages += 1
        chunk = msg.chunk
        if chunk is not None and self._whole_chunks:
            left = self._chunks_left.get(chunk.key)
            if left is not None:  # its chunk is written already
                if left > 1:
                    self._chunks_left[chunk.key] = left - 1
                else:
                    del self._chunks_left[chunk.key]
                return
            if all(self._channels.get(c) == c for c in chunk.index):
                self._file.add_chunk(chunk)
                self.whole_chunks_copied += 1
                if chunk.count > 1:
                    self._chunks_left[chunk.key] = chunk.count - 1
                return
        self._file.add_message(
            self._channels[msg.topic_id], msg.log_time, msg.publish_time, msg.sequence, msg.data
        )

    def add_output_topic(self, topic: str, msgtype: str, store: Typestore) -> int:
        """Register a new ros2msg/cdr (or ros1msg/ros1) channel."""
        try:
            text, _ = message_definition(store, msgtype, self.ros_version)
        except MessageError as err:
            raise OutputError(f"{self.path}: no definition for {msgtype} ({err})") from err
        enc = ("ros1msg", "ros1") if self.ros_version == 1 else ("ros2msg", "cdr")
        name = msgtype.replace("/msg/", "/") if self.ros_version == 1 else msgtype  # ROS 1 spells pkg/Type
        sid = self._schema(name, enc[0], text.encode())
        return self._channel(None, topic, enc[1], sid, {})

    def write(self, out_id: int, log_time: int, data: bytes, sequence: int = 0) -> None:
        """Write one message of a new channel (publish time = log time)."""
        self._file.add_message(out_id, log_time, log_time, sequence, data)
        self.messages += 1

    def add_attachment(self, att: Attachment) -> None:
        """Copy an attachment."""
        self._file.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Copy a metadata record."""
        self._file.add_metadata(name, data)

    def _close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._file.finish()
        finally:
            self._fh.close()


class BagWriter(AnnotatedWriter):
    """A ROS 1 bag (``annotated.bag``, or a converter's recording), written with rosbags' ROS 1 writer.

    Args:
        path: Final path.
        compression: ``bz2``, ``lz4`` or "" (none).
        chunk_threshold: Chunk size in bytes (None: the writer's default).
        callerid: The callerid of the connections this writer adds (None: none).
    """

    def __init__(
        self,
        path: Path,
        compression: str = "",
        chunk_threshold: int | None = None,
        callerid: str | None = "/agrisort_logs",
    ) -> None:
        super().__init__(path)
        self.tmp.unlink()  # the ROS 1 writer refuses to overwrite
        self._callerid = callerid
        self._writer = Ros1Writer(self.tmp)
        if chunk_threshold is not None:
            self._writer.chunk_threshold = chunk_threshold
        if compression:
            fmt = {"bz2": Ros1Writer.CompressionFormat.BZ2, "lz4": Ros1Writer.CompressionFormat.LZ4}.get(
                compression
            )
            if fmt is not None:
                self._writer.set_compression(fmt)
        self._writer.open()
        self._conns: dict[int, Any] = {}
        self._closed = False

    def add_input_topic(self, info: TopicInfo, store: Typestore) -> None:
        """Register a connection with the input's definition, md5sum, callerid and latching."""
        latching = info.metadata.get("latching")
        self._conns[info.id] = self._writer.add_connection(
            info.topic,
            info.msgtype,
            msgdef=info.definition.decode("utf-8", errors="replace"),
            md5sum=info.md5,
            callerid=info.metadata.get("callerid"),
            latching=int(latching) if latching and latching.isdigit() else None,
        )

    def copy(self, msg: RawMessage) -> None:
        """Copy one message at its time."""
        self._writer.write(self._conns[msg.topic_id], msg.log_time, msg.data)
        self.messages += 1

    def add_output_topic(self, topic: str, msgtype: str, store: Typestore) -> int:
        """Register a new connection with its ROS 1 definition and md5sum."""
        text, md5 = message_definition(store, msgtype, 1)
        conn = self._writer.add_connection(topic, msgtype, msgdef=text, md5sum=md5, callerid=self._callerid)
        key = -len(self._conns) - 1
        self._conns[key] = conn
        return key

    def write(self, out_id: int, log_time: int, data: bytes, sequence: int = 0) -> None:
        """Write one message of a new connection (ROS 1 bags keep no sequence number)."""
        self._writer.write(self._conns[out_id], log_time, data)
        self.messages += 1

    def _close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.close()
