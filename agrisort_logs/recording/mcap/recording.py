"""Reading MCAP recordings: one MCAP file, or the MCAP files of a ROS 2 bag, as one recording.

Each file is read by :class:`~agrisort_logs.recording.mcap.reader.McapFileReader` (indexed when its summary
is intact, streamed when it is not); this module joins their channels into topics and merges their messages
by log time.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from pathlib import Path

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.mcap.reader import McapFileReader
from agrisort_logs.recording.model import (
    Attachment,
    RawMessage,
    Recording,
    RecordingKind,
    TopicInfo,
    normalise_type,
)

__all__ = ["McapRecording"]


class McapRecording(Recording):
    """An MCAP file, or the MCAP files of a ROS 2 bag folder, their messages merged by log time.

    A bag split into several files gives one stream: each file's messages come in log-time order, and the
    files' streams are merged (a k-way merge, one message held per file), ties in the order of ``files``.

    Args:
        path: The recording as the user gave it (file or folder).
        files: The MCAP files (default: ``[path]``), in the bag's order.
        kind: ``mcap`` or ``ros2-mcap``.

    Raises:
        RecordingError: A file cannot be opened or is not an MCAP file.
    """

    def __init__(self, path: Path, files: list[Path] | None = None, kind: RecordingKind = "mcap") -> None:
        super().__init__()
        self.path = path
        self.kind = kind
        self._files: list[McapFileReader] = []
        try:
            for file in files or [path]:
                self._files.append(McapFileReader(file))
        except BaseException:
            self.close()
            raise
        self.profile = self._files[0].profile
        self.ros_version = 1 if self.profile == "ros1" else 2
        self._topics: dict[int, TopicInfo] = {}
        self._local: list[dict[int, int]] = []  # per file: channel id -> topic id
        keys: dict[tuple[str, str, str, bytes], int] = {}
        for f in self._files:
            local: dict[int, int] = {}
            for cid, ch in sorted(f.channels.items()):
                schema = f.schemas.get(ch.schema_id)
                name = schema.name if schema is not None else ""
                sdata = bytes(schema.data) if schema is not None else b""
                key = (ch.topic, ch.message_encoding, name, sdata)
                tid = keys.get(key)
                if tid is None:
                    tid = cid if len(self._files) == 1 else len(keys) + 1
                    keys[key] = tid
                    self._topics[tid] = TopicInfo(
                        id=tid,
                        topic=ch.topic,
                        msgtype=normalise_type(name),
                        schema_name=name,
                        encoding=ch.message_encoding,
                        schema_encoding=schema.encoding if schema is not None else "",
                        definition=sdata,
                        count=0,
                        metadata=dict(ch.metadata),
                        schema_id=ch.schema_id,
                    )
                local[cid] = tid
                old = self._topics[tid]
                self._topics[tid] = _with_count(old, (old.count or 0) + f.counts.get(cid, 0))
            self._local.append(local)
        self.damage = [d for f in self._files for d in f.damage]

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The topics, by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in nanoseconds, or None when there are no messages."""
        ranges = [f.time_range for f in self._files if f.time_range is not None]
        if not ranges:
            return None
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    @property
    def summary_sections(self) -> list[str] | None:
        """The kinds of record the files' summaries hold, each named once (first file's order first)."""
        return list(dict.fromkeys(name for f in self._files for name in f.summary_sections))

    @property
    def chunk_compression(self) -> str | None:
        """The compression of the first file's first chunk (``""``: uncompressed; None: no chunk index)."""
        chunks = self._files[0].chunk_indexes
        return chunks[0].compression if chunks else None

    @property
    def indexed(self) -> bool:
        """True when every file was read through an intact index."""
        return all(f.indexed for f in self._files)

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in log-time order: the files of a split bag merged, ties in file order."""
        streams = [
            self._file_messages(f, local, topic_ids)
            for f, local in zip(self._files, self._local, strict=True)
        ]
        try:
            yield from streams[0] if len(streams) == 1 else heapq.merge(*streams, key=_log_time)
        except OSError as err:
            raise RecordingError(
                f"{self.path}: read error ({err.strerror}); check the disk and retry"
            ) from err
        finally:
            self._sync_damage()

    def _file_messages(
        self, f: McapFileReader, local: dict[int, int], topic_ids: set[int] | None
    ) -> Iterator[RawMessage]:
        """One file's messages in log-time order, on the recording's topic ids."""
        wanted = None if topic_ids is None else {c for c, t in local.items() if t in topic_ids}
        # a chunk is copied whole only where its channel ids are the topic ids and its bytes are the messages
        whole = len(self._files) == 1 and not self.message_compression
        for log_time, cid, seq, pub, data, chunk in f.messages(wanted):
            if self.message_compression:
                data = self._decompress(data)
            yield RawMessage(local[cid], log_time, pub, seq, data, chunk if whole else None)

    def _sync_damage(self) -> None:
        for d in (d for f in self._files for d in f.damage):
            if d not in self.damage:
                self.damage.append(d)

    def attachments(self) -> Iterator[Attachment]:
        """The attachments, read one at a time."""
        for f in self._files:
            for offset in f.attachment_offsets:
                att = f.read_attachment(offset)
                if att is not None:
                    yield att
        self._sync_damage()

    def metadata(self) -> Iterator[tuple[str, dict[str, str]]]:
        """The metadata records."""
        for f in self._files:
            for offset in f.metadata_offsets:
                md = f.read_metadata(offset)
                if md is not None:
                    yield md
        self._sync_damage()

    def close(self) -> None:
        """Close the files."""
        for f in self._files:
            f.fh.close()


def _log_time(msg: RawMessage) -> int:
    return msg.log_time


def _with_count(info: TopicInfo, count: int) -> TopicInfo:
    return TopicInfo(
        id=info.id,
        topic=info.topic,
        msgtype=info.msgtype,
        schema_name=info.schema_name,
        encoding=info.encoding,
        schema_encoding=info.schema_encoding,
        definition=info.definition,
        md5=info.md5,
        count=count,
        metadata=info.metadata,
        schema_id=info.schema_id,
    )
