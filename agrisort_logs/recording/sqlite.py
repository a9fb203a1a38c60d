"""ROS 2 SQLite bags (``.db3``), read with the standard library's sqlite3, read-only."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.model import Damage, RawMessage, Recording, TopicInfo, normalise_type

__all__ = ["Db3Recording"]


class Db3Recording(Recording):
    """The ``.db3`` files of a ROS 2 bag, read one after the other in timestamp order.

    The databases are opened read-only and immutable, so that not even a journal file is created beside
    them. Message definitions come from the ``message_definitions`` table where the bag has one (Iron and
    newer); older bags name only their types, which are then looked up in the ROS 2 type store.

    Args:
        path: The recording (bag folder or ``.db3`` file).
        files: The database files.

    Raises:
        RecordingError: A file is not a ROS 2 SQLite bag.
    """

    def __init__(self, path: Path, files: list[Path]) -> None:
        super().__init__()
        self.path = path
        self.kind = "ros2-db3"
        self.ros_version = 2
        self._dbs: list[tuple[Path, sqlite3.Connection, dict[int, int]]] = []
        self._topics: dict[int, TopicInfo] = {}
        keys: dict[tuple[str, str], int] = {}
        try:
            for f in files:
                db = sqlite3.connect(f"file:{quote(str(f.resolve()))}?mode=ro&immutable=1", uri=True)
                db.text_factory = lambda raw: raw.decode("utf-8", errors="replace")
                self._dbs.append((f, db, {}))
                defs: dict[str, tuple[str, str]] = {}
                tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if "message_definitions" in tables:
                    for typ, enc, text in db.execute(
                        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
                    ):
                        defs[str(typ)] = (str(enc), str(text))
                counts = dict(
                    db.execute("SELECT topic_id, count(*) FROM messages GROUP BY topic_id").fetchall()
                )
                for tid, name, typ, fmt in db.execute(
                    "SELECT id, name, type, serialization_format FROM topics"
                ):
                    key = (str(name), str(typ))
                    gid = keys.setdefault(key, len(keys) + 1)
                    self._dbs[-1][2][int(tid)] = gid
                    enc, text = defs.get(str(typ), ("", ""))
                    old = self._topics.get(gid)
                    self._topics[gid] = TopicInfo(
                        id=gid,
                        topic=str(name),
                        msgtype=normalise_type(str(typ)),
                        schema_name=str(typ),
                        encoding=str(fmt),
                        schema_encoding={"ros2msg": "ros2msg", "ros2idl": "ros2idl"}.get(enc, "")
                        if text
                        else "",
                        definition=text.encode(),
                        count=(old.count or 0 if old else 0) + int(counts.get(tid, 0)),
                    )
        except (sqlite3.Error, ValueError, TypeError, OverflowError) as err:
            self.close()
            what = " ".join(str(err).split())  # sqlite quotes schema statements, newlines included
            raise RecordingError(f"{path}: not a readable ROS 2 SQLite bag ({what}); check the file") from err

    @property
    def topics(self) -> dict[int, TopicInfo]:
        """The topics, by id."""
        return self._topics

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message time in nanoseconds."""
        lo: int | None = None
        hi: int | None = None
        for f, db, _ in self._dbs:
            try:
                a, b = db.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
            except (sqlite3.Error, ValueError, TypeError) as err:
                self.damage.append(Damage(-1, f"{f.name}: time range unreadable ({err})", False))
                continue
            if a is not None:
                lo = a if lo is None else min(lo, a)
                hi = b if hi is None else max(hi, b)
        return None if lo is None or hi is None else (int(lo), int(hi))

    def messages(self, topic_ids: set[int] | None = None) -> Iterator[RawMessage]:
        """Messages in timestamp order, streamed from the database cursor."""
        for f, db, local in self._dbs:
            wanted = [t for t, g in local.items() if topic_ids is None or g in topic_ids]
            if not wanted:
                continue
            marks = ",".join("?" * len(wanted))
            try:
                cur = db.execute(
                    f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                    "ORDER BY timestamp, id",
                    wanted,
                )
                for tid, stamp, data in cur:
                    raw = bytes(data)
                    if self.message_compression:
                        raw = self._decompress(raw)
                    yield RawMessage(local[int(tid)], int(stamp), int(stamp), 0, raw)
            except (sqlite3.Error, ValueError, TypeError, OverflowError) as err:
                self.damage.append(Damage(-1, f"{f.name}: reading stopped at a damaged part ({err})", False))

    def close(self) -> None:
        """Close the databases."""
        for _f, db, _ in self._dbs:
            db.close()
