"""ROS 2 SQLite bags (``.db3``), read with the standard library's sqlite3, read-only.

A damaged file (cut off part way, most often) is read row by row
(:mod:`~agrisort_logs.recording.sqliterecover`): every message that can still be read is kept, and the
recording says it is truncated and how many messages were recovered.
"""

from __future__ import annotations

import heapq
import shutil
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.model import (
    Damage,
    RawMessage,
    Recording,
    TopicInfo,
    in_time_order,
    normalise_type,
)
from agrisort_logs.recording.sqliterecover import RowReader, connect, partial_page, whole_pages_copy

__all__ = ["Db3Recording"]

_ERRORS = (sqlite3.Error, ValueError, TypeError, OverflowError)
"""What a damaged database raises from sqlite3 (and from reading its values)."""


@dataclass
class _Db3File:
    """One database of the bag.

    Attributes:
        path: The file as given.
        db: The connection.
        local: The file's topic ids -> the recording's.
        damaged: The file is damaged and read row by row.
        time_range: The first and last timestamps the row-by-row scan found (damaged files only).
        copy: A temporary folder holding a copy of the file's whole pages, removed on close.
    """

    path: Path
    db: sqlite3.Connection
    local: dict[int, int] = field(default_factory=dict)
    damaged: bool = False
    time_range: tuple[int, int] | None = None
    copy: Path | None = None

    def close(self) -> None:
        """Close the connection and remove the copy, if any."""
        self.db.close()
        if self.copy is not None:
            shutil.rmtree(self.copy, ignore_errors=True)


_TopicRow = tuple[int, str, str, str, str, str]
"""(topic id, name, type, serialisation format, definition encoding, definition text)."""


def _read_topics(db: sqlite3.Connection) -> list[_TopicRow]:
    """A database's topics, with their definitions where it has a ``message_definitions`` table."""
    defs: dict[str, tuple[str, str]] = {}
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if "message_definitions" in tables:
        for typ, enc, text in db.execute(
            "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
        ):
            defs[str(typ)] = (str(enc), str(text))
    rows = []
    for tid, name, typ, fmt in db.execute("SELECT id, name, type, serialization_format FROM topics"):
        enc, text = defs.get(str(typ), ("", ""))
        rows.append((int(tid), str(name), str(typ), str(fmt), enc, text))
    return rows


class Db3Recording(Recording):
    """The ``.db3`` files of a ROS 2 bag, their messages merged by timestamp.

    The databases are opened read-only and immutable, so that not even a journal file is created beside
    them. Message definitions come from the ``message_definitions`` table where the bag has one (Iron and
    newer); older bags name only their types, which are then looked up in the ROS 2 type store. A bag split
    into several files gives one stream, merged by timestamp (ties in the order of ``files``). A damaged
    file (cut off part way) is read row by row: the messages that can be read are kept, and noted as damage.

    Args:
        path: The recording (bag folder or ``.db3`` file).
        files: The database files, in the bag's order.

    Raises:
        RecordingError: A file is not a ROS 2 SQLite bag, or so damaged that not even its topics can be read.
    """

    def __init__(self, path: Path, files: list[Path]) -> None:
        super().__init__()
        self.path = path
        self.kind = "ros2-db3"
        self.ros_version = 2
        self._files: list[_Db3File] = []
        self._topics: dict[int, TopicInfo] = {}
        self._keys: dict[tuple[str, str], int] = {}
        try:
            for f in files:
                self._open(f)
        except BaseException:
            self.close()
            raise

    def _open(self, f: Path) -> None:
        partial = partial_page(f)
        if partial:  # cut off: SQLite would read the missing end of the last page as zeros
            self._recover(f, f"it ends {partial} bytes into a page, which is left out", None)
            return
        try:
            file = _Db3File(f, connect(f))
        except _ERRORS as err:
            raise self._unreadable(str(err)) from err
        try:
            counts = dict(
                file.db.execute("SELECT topic_id, count(*) FROM messages GROUP BY topic_id").fetchall()
            )
            topics = _read_topics(file.db)
        except _ERRORS as err:
            file.close()
            if not isinstance(err, sqlite3.DatabaseError):
                raise self._unreadable(str(err)) from err
            self._recover(f, str(err), err)
            return
        self._join(file, topics, counts)

    def _recover(self, f: Path, what: str, cause: BaseException | None) -> None:
        """Read a damaged file row by row; raise a RecordingError saying ``what`` when not even that works.

        Args:
            f: The file.
            what: What is wrong with it.
            cause: The error that says so, if any.
        """
        try:
            copied = whole_pages_copy(f)
        except OSError as copy_err:
            raise RecordingError(
                f"{self.path}: {f.name} is damaged and the copy to recover it from cannot be written "
                f"({copy_err.strerror}); free space in the temporary folder and retry"
            ) from copy_err
        folder = copied.parent if copied else None
        try:
            db = connect(copied or f, damaged=True)
        except _ERRORS as err:
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)
            raise self._unreadable(f"{what}; nothing can be recovered from it") from cause or err
        file = _Db3File(f, db, damaged=True, copy=folder)
        counts: dict[int, int] = {}
        first, last, n = None, None, 0
        rows = RowReader(file.db)
        try:
            topics = _read_topics(file.db)
            file.db.execute("SELECT id, topic_id, timestamp, data FROM messages LIMIT 0").fetchall()
            # substr(data, -1) follows the data's overflow pages to the end, so that a row whose data runs
            # into a lost page is found here, without copying the data into Python
            for _id, tid, stamp, end in rows.rows("topic_id, timestamp, substr(data, -1)"):
                if isinstance(tid, int) and isinstance(stamp, int) and isinstance(end, bytes):
                    counts[tid] = counts.get(tid, 0) + 1
                    first = stamp if first is None else min(first, stamp)
                    last = stamp if last is None else max(last, stamp)
                    n += 1
        except _ERRORS as err:
            file.close()
            raise self._unreadable(f"{what}; nothing can be recovered from it") from cause or err
        except BaseException:
            file.close()
            raise
        file.time_range = None if first is None or last is None else (first, last)
        self._join(file, topics, counts)
        reason = f"{f.name}: the database is cut off or damaged ({' '.join(what.split())}); "
        reason += f"{n} messages recovered row by row"
        if rows.unreadable:
            reason += f", {rows.unreadable} more unreadable"
        self.damage.append(Damage(-1, reason, True))

    def _unreadable(self, what: str) -> RecordingError:
        what = " ".join(what.split())  # sqlite quotes schema statements, newlines included
        return RecordingError(f"{self.path}: not a readable ROS 2 SQLite bag ({what}); check the file")

    def _join(self, file: _Db3File, topics: list[_TopicRow], counts: dict[int, int]) -> None:
        """Add a file's topics to the recording's (the same name and type: the same topic), and the file."""
        for tid, name, typ, fmt, enc, text in topics:
            gid = self._keys.setdefault((name, typ), len(self._keys) + 1)
            file.local[tid] = gid
            old = self._topics.get(gid)
            self._topics[gid] = TopicInfo(
                id=gid,
                topic=name,
                msgtype=normalise_type(typ),
                schema_name=typ,
                encoding=fmt,
                schema_encoding={"ros2msg": "ros2msg", "ros2idl": "ros2idl"}.get(enc, "") if text else "",
                definition=text.encode(),
                count=(old.count or 0 if old else 0) + int(counts.get(tid, 0)),
            )
        self._files.append(file)

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The topics, by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message time in nanoseconds."""
        lo: int | None = None
        hi: int | None = None
        for f in self._files:
            if f.damaged:
                a, b = f.time_range or (None, None)
            else:
                try:
                    a, b = f.db.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
                except _ERRORS as err:
                    self.damage.append(Damage(-1, f"{f.path.name}: time range unreadable ({err})", False))
                    continue
            if a is not None and b is not None:
                lo = a if lo is None else min(lo, a)
                hi = b if hi is None else max(hi, b)
        return None if lo is None or hi is None else (int(lo), int(hi))

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in timestamp order (ties in file order), streamed from the database cursors."""
        streams = []
        for f in self._files:
            wanted = [t for t, g in f.local.items() if topic_ids is None or g in topic_ids]
            if wanted:
                streams.append(
                    in_time_order(self._recovered(f, wanted)) if f.damaged else self._rows(f, wanted)
                )
        yield from streams[0] if len(streams) == 1 else heapq.merge(*streams, key=_log_time)

    def _message(self, f: _Db3File, tid: int, stamp: int, data: bytes) -> RawMessage:
        raw = bytes(data)
        if self.message_compression:
            raw = self._decompress(raw)
        return RawMessage(f.local[int(tid)], int(stamp), int(stamp), 0, raw)

    def _rows(self, f: _Db3File, wanted: list[int]) -> Iterator[RawMessage]:
        """An intact file's messages in timestamp order, through its timestamp index."""
        marks = ",".join("?" * len(wanted))
        try:
            cur = f.db.execute(
                f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                "ORDER BY timestamp, id",
                wanted,
            )
            for tid, stamp, data in cur:
                yield self._message(f, tid, stamp, data)
        except _ERRORS as err:
            self.damage.append(Damage(-1, f"{f.path.name}: reading stopped at a damaged part ({err})", False))

    def _recovered(self, f: _Db3File, wanted: list[int]) -> Iterator[RawMessage]:
        """A damaged file's readable messages in rowid order (the order they were written in)."""
        marks = ",".join("?" * len(wanted))
        columns = f"topic_id, timestamp, CASE WHEN topic_id IN ({marks}) THEN data END"
        for _id, tid, stamp, data in RowReader(f.db).rows(columns, wanted):
            if isinstance(data, bytes) and isinstance(tid, int) and isinstance(stamp, int):
                yield self._message(f, tid, stamp, data)

    def close(self) -> None:
        """Close the databases (and remove the copies made to recover damaged ones)."""
        for f in self._files:
            f.close()


def _log_time(msg: RawMessage) -> int:
    return msg.log_time
