"""The rows of a damaged ROS 2 SQLite bag that can still be read, without ever writing to it.

A ``.db3`` file cut off (a copy that stopped part way, a recorder that died) is "malformed" to SQLite as a
whole: its header counts more pages than the file holds. With ``writable_schema`` set (on a read-only,
immutable connection, so nothing is written) SQLite reads the pages that are there, and a query fails only
where it reaches one that is not. A file that ends inside a page is first copied, whole pages only, to a
temporary folder: SQLite would read the missing end of that page as zeros and give rows with wrong bytes.

:class:`RowReader` then reads the ``messages`` table in rowid order: a range scan runs until it fails; the
row it failed on is tried alone (a row whose data runs into a lost overflow page is skipped); where the
b-tree page that holds the next rows is lost, probes at growing steps find the next rowid that can be
reached, and a bisection finds the first one after the gap.
"""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

__all__ = ["MAX_ROWID", "MIN_ROWID", "RowReader", "connect", "page_size", "partial_page", "whole_pages_copy"]

MIN_ROWID, MAX_ROWID = -(2**63), 2**63 - 1
_COPY_BLOCK = 1 << 20


def connect(path: Path, *, damaged: bool = False) -> sqlite3.Connection:
    """A read-only, immutable connection (no journal or lock file is made beside the file).

    Args:
        path: The database file.
        damaged: Read a damaged file: pages that are there are read, a missing one fails the query that
            reaches it (``PRAGMA writable_schema``; nothing can be written through this connection).
    """
    db = sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro&immutable=1", uri=True)
    db.text_factory = lambda raw: raw.decode("utf-8", errors="replace")
    if damaged:
        db.execute("PRAGMA writable_schema=ON")
    return db


def page_size(path: Path) -> int:
    """The page size the SQLite header declares (0 when the header is unreadable or invalid)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(18)
    except OSError:
        return 0
    if len(head) < 18:
        return 0
    size = int.from_bytes(head[16:18], "big")
    size = 65536 if size == 1 else size
    return size if size >= 512 and size & (size - 1) == 0 else 0


def partial_page(path: Path) -> int:
    """How many bytes the file holds past its last whole page (0 for a whole file or no valid header).

    A database file is a whole number of pages: bytes past the last whole page mean the file was cut.
    """
    try:
        size = path.stat().st_size
    except OSError:
        return 0
    ps = page_size(path)
    return size % ps if ps and size > ps else 0


def whole_pages_copy(path: Path) -> Path | None:
    """A copy of the file's whole pages in a new temporary folder, when the file ends inside a page.

    Returns:
        The copy (the caller removes its folder), or None when the file ends on a page boundary, so that it
        is read where it is.

    Raises:
        OSError: The copy cannot be written.
    """
    partial = partial_page(path)
    if not partial:
        return None
    keep = path.stat().st_size - partial
    folder = Path(tempfile.mkdtemp(prefix="agrisort-db3-"))
    try:
        copy = folder / path.name
        with path.open("rb") as src, copy.open("wb") as dst:
            left = keep
            while left:
                block = src.read(min(_COPY_BLOCK, left))
                if not block:
                    break
                dst.write(block)
                left -= len(block)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return copy


class RowReader:
    """Every row of a damaged ``messages`` table that can be read, in rowid order.

    Attributes:
        unreadable: Rows found whose columns cannot be read (their data runs into a lost page).
        gaps: Stretches of rowids skipped because the b-tree page that holds them is lost.
    """

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db
        self.unreadable = 0
        self.gaps = 0

    def _next_id(self, at: int) -> int | None:
        """The first rowid >= ``at`` (None: no more rows). Raises sqlite3.DatabaseError at a lost page."""
        row = self.db.execute(
            "SELECT id FROM messages NOT INDEXED WHERE id >= ? ORDER BY id LIMIT 1", (at,)
        ).fetchone()
        if row is None:
            return None
        found = int(row[0])
        if found < at:  # a damaged page out of key order: treat it as lost
            raise sqlite3.DatabaseError("rowid out of order")
        return found

    def _probe(self, at: int) -> tuple[bool, int | None]:
        try:
            return True, self._next_id(at)
        except sqlite3.DatabaseError:
            return False, None

    def _past_gap(self, at: int) -> int | None:
        """The first rowid that can be reached after ``at``, where the page holding ``at`` is lost."""
        failed, step = at, 1
        while True:
            if failed >= MAX_ROWID:
                return None
            probe = min(at + step, MAX_ROWID)
            ok, found = self._probe(probe)
            if ok:
                break
            failed, step = probe, step * 2
        while probe - failed > 1:  # probes at ``failed`` fail and at ``probe`` succeed: where do they start?
            mid = (failed + probe) // 2
            ok, first = self._probe(mid)
            if ok:
                probe, found = mid, first
            else:
                failed = mid
        self.gaps += 1
        return found

    def rows(self, columns: str, params: Sequence[Any] = ()) -> Iterator[tuple[Any, ...]]:
        """``(id, *columns)`` of every row that can be read, in rowid order.

        Args:
            columns: The SQL of the columns after ``id`` (its ``?`` placeholders take ``params``).
            params: Values for the placeholders in ``columns``.
        """
        sql = f"SELECT id, {columns} FROM messages NOT INDEXED WHERE id >= ? ORDER BY id"
        at: int = MIN_ROWID
        while True:
            ok, nxt = self._probe(at)
            if not ok:
                nxt = self._past_gap(at)
            if nxt is None:
                return
            last: int | None = None
            try:
                for row in self.db.execute(sql, (*params, nxt)):
                    rowid = int(row[0])
                    if last is not None and rowid <= last:
                        continue  # a damaged page out of key order
                    last = rowid
                    yield row
                return
            except sqlite3.DatabaseError:
                pass
            if last is None:  # the row the scan started on cannot be read
                self.unreadable += 1
                last = nxt
            if last >= MAX_ROWID:
                return
            at = last + 1
