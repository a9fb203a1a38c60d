"""Which vine row the robot is in over time.

A :class:`RowTimeline` is a list of change points ``(start_ns, row_id)``: from each change point on,
until the next, the robot is in that row (``None``: unassigned, e.g. on the headland). Before the first
change point it is unassigned. Timelines come from one row for a whole file (:meth:`RowTimeline.single`),
a CSV of time ranges (:meth:`RowTimeline.from_csv`) or a topic whose latest value names the current row
(:meth:`RowTimeline.from_values`). :func:`row_from_metadata` reads a recording's row from its metadata.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agrisort_logs.count.errors import RowMetadataError, RowRangesError

__all__ = ["ROWS_CSV_COLUMNS", "RowTimeline", "parse_time_ns", "row_from_metadata"]

ROWS_CSV_COLUMNS = ("recording", "row_id", "start", "end")
"""The columns a rows CSV must have (others are ignored)."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_FRACTION = re.compile(r"(\d{2}:\d{2}:\d{2})[.,](\d+)")
_MIN_NS = int(np.iinfo(np.int64).min)
_MAX_NS = int(np.iinfo(np.int64).max)


def parse_time_ns(text: str) -> int:
    """Parse a time given as integer nanoseconds since the epoch or as an ISO-8601 date and time.

    ISO-8601 times without a timezone are UTC. Fractions of a second keep up to nanoseconds
    (``2024-09-12T10:00:00.123456789Z``). A string of digits only is nanoseconds, never a basic-format date.

    Args:
        text: The time, e.g. ``1726135200000000000``, ``2024-09-12T10:00:00Z`` or
            ``2024-09-12 12:00:00+02:00``.

    Returns:
        Nanoseconds since 1970-01-01 UTC.

    Raises:
        ValueError: ``text`` is neither (the message says which forms are accepted).
    """
    s = text.strip()
    if re.fullmatch(r"[+-]?\d+", s):
        if len(s.lstrip("+-").lstrip("0")) > 19:  # int64 nanoseconds have at most 19 digits
            raise ValueError(f"time {text[:30]!r}... ({len(s)} digits) is out of range (1677 to 2262)")
        return _in_range(text, int(s))
    frac_ns = 0
    m = _FRACTION.search(s)
    if m is not None:
        digits = m.group(2)
        if len(digits) > 9:
            raise ValueError(f"time {text!r} has more than 9 digits of fractional seconds")
        frac_ns = int(digits.ljust(9, "0"))
        s = s[: m.start()] + m.group(1) + s[m.end() :]
    try:
        dt = datetime.fromisoformat(s)
    except ValueError as err:
        raise ValueError(
            f"time {text!r} is neither integer nanoseconds nor ISO-8601 (e.g. 2024-09-12T10:00:00Z)"
        ) from err
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    delta = dt - _EPOCH
    ns = (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1_000 + frac_ns
    return _in_range(text, ns)


def _in_range(text: str, ns: int) -> int:
    """``ns``, or ValueError when int64 nanoseconds cannot hold it (before 1677 or after 2262)."""
    if not _MIN_NS < ns < _MAX_NS:
        raise ValueError(f"time {text!r} is out of range (1677 to 2262)")
    return ns


class _Range(NamedTuple):
    """One range of a rows CSV: [start, end) in row ``row_id``, from CSV line ``line``."""

    start: int
    end: int
    row_id: str
    line: int


def _names(recording: str | Path) -> set[str]:
    """The names a recording goes by: as given, its file or folder name, and its stem (what outputs use).

    A rows CSV line is the recording's when the two sets of names meet.
    """
    p = Path(recording)
    return {str(recording), p.name, p.stem}


class RowTimeline:
    """Which row the robot is in over time, as change points.

    Args:
        starts_ns: The change points' stamps, in nanoseconds; sorted or not (ties keep the given order,
            the later one wins).
        rows: The row from each change point on; ``None`` for unassigned.

    Raises:
        ValueError: The two have different lengths.
    """

    def __init__(self, starts_ns: ArrayLike, rows: Sequence[str | None]) -> None:
        starts = np.asarray(starts_ns, dtype=np.int64).reshape(-1)
        if len(starts) != len(rows):
            raise ValueError(f"{len(starts)} change points but {len(rows)} rows")
        order = np.argsort(starts, kind="stable")
        kept_starts: list[int] = []
        kept_rows: list[str | None] = []
        for i in order.tolist():
            start, row = int(starts[i]), rows[i]
            if kept_starts and kept_starts[-1] == start:  # same stamp: the later one wins
                kept_rows[-1] = row
            else:
                kept_starts.append(start)
                kept_rows.append(row)
            if len(kept_rows) >= 2 and kept_rows[-1] == kept_rows[-2]:  # no change: drop it
                kept_starts.pop()
                kept_rows.pop()
        while kept_rows and kept_rows[0] is None:  # unassigned at the start is the default anyway
            kept_starts.pop(0)
            kept_rows.pop(0)
        self._starts: NDArray[np.int64] = np.array(kept_starts, dtype=np.int64)
        # one unassigned entry after the real ones: index -1 (before the first change point) lands on it
        self._lookup: NDArray[np.object_] = np.array([*kept_rows, None], dtype=object)

    @classmethod
    def single(cls, row_id: str) -> RowTimeline:
        """A timeline that is one row throughout (the row given for a whole file).

        Raises:
            ValueError: ``row_id`` is empty.
        """
        row = str(row_id).strip()
        if not row:
            raise ValueError("the row id is empty; give the row's name or number")
        return cls([_MIN_NS], [row])

    @classmethod
    def from_values(cls, stamps_ns: ArrayLike, values: Iterable[str | int | None]) -> RowTimeline:
        """A timeline from a topic whose latest message names the current row.

        Each message (``std_msgs/String`` or ``std_msgs/Int32`` data, given as text) makes its value the
        row from its stamp on. Empty text or ``None`` means unassigned from then on. Before the first
        message the row is unassigned.

        Args:
            stamps_ns: The messages' stamps (header stamps or log times), in nanoseconds.
            values: Their data, in the same order.

        Raises:
            ValueError: ``stamps_ns`` and ``values`` have different lengths.
        """
        rows = [None if v is None or not str(v).strip() else str(v).strip() for v in values]
        return cls(stamps_ns, rows)

    @classmethod
    def from_csv(cls, path: str | Path, recording: str | Path, *, required: bool = True) -> RowTimeline:
        """A timeline from a CSV of time ranges, one range per line.

        The CSV has a header with the columns ``recording,row_id,start,end`` (others are ignored). Only the
        lines whose ``recording`` names ``recording`` are used: as given, by file or folder name, or by
        stem, on either side (``walk1``, ``walk1.mcap`` and ``/data/walk1.mcap`` all name ``walk1.mcap``).
        Each range is ``[start, end)``: ``end`` itself is already outside; an empty ``end`` runs to the end
        of the recording. ``start`` and ``end`` are integer
        nanoseconds or ISO-8601 (naive = UTC). Times between ranges are unassigned.

        Args:
            path: The CSV file.
            recording: The recording's path or name.
            required: When true, a CSV with no range for the recording is an error; when false, the
                timeline is then all unassigned.

        Raises:
            RowRangesError: The file is missing or unreadable, lacks a column, has a bad value, an empty
                row id, an end not after its start, two overlapping ranges for the recording (naming both
                lines), or (with ``required``) no range for the recording.
        """
        p = Path(path)
        names = _names(recording)
        ranges: list[_Range] = []
        seen: list[str] = []
        try:
            with p.open(newline="", encoding="utf-8-sig") as fh:
                reader = csv.DictReader(fh, skipinitialspace=True)
                header = [(h or "").strip() for h in reader.fieldnames or []]
                missing = [c for c in ROWS_CSV_COLUMNS if c not in header]
                if missing:
                    raise RowRangesError(
                        f"{p}: missing column(s) {', '.join(missing)} "
                        f"(header: {','.join(header) or 'none'}); "
                        f"a rows CSV needs the comma-separated columns {','.join(ROWS_CSV_COLUMNS)}"
                    )
                reader.fieldnames = header
                for rec in reader:
                    line = reader.line_num
                    name = (rec.get("recording") or "").strip()
                    if name not in seen:
                        seen.append(name)
                    if not name or not _names(name) & names:
                        continue
                    ranges.append(_parse_range(p, line, rec))
        except OSError as err:
            raise RowRangesError(f"{p}: cannot read the rows CSV ({err.strerror}); check the path") from err
        except UnicodeDecodeError as err:
            raise RowRangesError(f"{p}: not a UTF-8 text file; save the rows CSV as UTF-8") from err
        except csv.Error as err:
            raise RowRangesError(f"{p}: malformed CSV ({err}); fix the file") from err
        if not ranges and required:
            listed = ", ".join(seen[:8]) + (", ..." if len(seen) > 8 else "")
            raise RowRangesError(
                f"{p}: no range for recording {Path(recording).name!r} "
                f"(recordings listed: {listed or 'none'}); add its ranges or fix its name"
            )
        ranges.sort(key=lambda r: (r.start, r.line))
        starts: list[int] = []
        rows: list[str | None] = []
        prev: _Range | None = None
        for cur in ranges:
            if prev is not None and cur.start < prev.end:
                raise RowRangesError(
                    f"{p}: line {cur.line} (row {cur.row_id}) overlaps line {prev.line} (row {prev.row_id}) "
                    f"for recording {Path(recording).name!r}; a recording is in one row at a time"
                )
            starts += [cur.start, cur.end]
            rows += [cur.row_id, None]
            prev = cur
        return cls(starts, rows)

    @property
    def change_points(self) -> list[tuple[int, str | None]]:
        """The change points ``(start_ns, row_id)``, sorted; the row is unassigned before the first."""
        return [(int(s), r) for s, r in zip(self._starts.tolist(), self._lookup[:-1].tolist(), strict=True)]

    @property
    def row_ids(self) -> list[str]:
        """The distinct rows of the timeline, in order of first appearance."""
        return list(dict.fromkeys(r for r in self._lookup.tolist() if r is not None))

    def row_at(self, stamps_ns: ArrayLike) -> list[str | None]:
        """The row at each stamp (``None`` where unassigned).

        Args:
            stamps_ns: Stamps in nanoseconds, any order.

        Returns:
            One row id or ``None`` per stamp.
        """
        return list(self._lookup[self._entry_at(stamps_ns)].tolist())

    def _entry_at(self, stamps_ns: ArrayLike) -> NDArray[np.intp]:
        """Each stamp's index into ``_lookup`` (-1, before the first change point: its unassigned end)."""
        t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        return np.searchsorted(self._starts, t, side="right") - 1

    def row_codes(self, stamps_ns: ArrayLike) -> tuple[NDArray[np.int32], list[str]]:
        """The row at each stamp as a code into a list of row ids (-1 where unassigned).

        What :meth:`row_at` gives, without a Python string per stamp.

        Args:
            stamps_ns: Stamps in nanoseconds, any order.

        Returns:
            One code per stamp, and the row ids the codes index.
        """
        names = self.row_ids
        code_of = {name: i for i, name in enumerate(names)}
        lookup = np.array([-1 if r is None else code_of[r] for r in self._lookup.tolist()], np.int32)
        return lookup[self._entry_at(stamps_ns)], names

    def __repr__(self) -> str:
        return f"RowTimeline({self.change_points!r})"


def _parse_range(path: Path, line: int, rec: Mapping[str, str | None]) -> _Range:
    """One CSV line's range; RowRangesError naming the file and line when a value is bad."""
    row = (rec.get("row_id") or "").strip()
    if not row:
        raise RowRangesError(f"{path}: line {line}: empty row_id; give each range its row")
    times: list[int] = []
    for col in ("start", "end"):
        text = (rec.get(col) or "").strip()
        if col == "end" and not text:
            times.append(_MAX_NS)
            continue
        try:
            times.append(parse_time_ns(text))
        except ValueError as err:
            raise RowRangesError(f"{path}: line {line}: bad {col}: {err}") from err
    start, end = times
    if end <= start:
        raise RowRangesError(f"{path}: line {line}: end is not after start; fix the range")
    return _Range(start, end, row, line)


def _flatten(metadata: Mapping[str, object], prefix: str = "") -> dict[str, object]:
    """Every leaf of nested mappings, keyed by its path joined with ``/``."""
    out: dict[str, object] = {}
    for k, v in metadata.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{key}/"))
        else:
            out[key] = v
    return out


def row_from_metadata(metadata: Mapping[str, object], key: str, source: str | Path | None = None) -> str:
    """A recording's row from its metadata (MCAP metadata records, a bag's custom data).

    ``key`` is looked up as a top-level key, then as a ``/``-joined path into nested mappings
    (``custom_data/row``), then as the last part of such a path when exactly one leaf is named so.

    Args:
        metadata: The metadata; values may be nested mappings.
        key: The key naming the row.
        source: The recording, for the error message.

    Returns:
        The row id (numbers as text).

    Raises:
        RowMetadataError: No such key (the message lists the keys there are), several leaves of that name
            with different values, or an empty value.
    """
    where = f"{source}: " if source is not None else ""
    flat = _flatten(metadata)
    if key in metadata and not isinstance(metadata[key], Mapping):
        value = metadata[key]
    elif key in flat:
        value = flat[key]
    else:
        hits = {k: v for k, v in flat.items() if k.rsplit("/", 1)[-1] == key}
        if not hits:
            keys = sorted(flat)
            listed = ", ".join(keys[:20]) + (", ..." if len(keys) > 20 else "")
            raise RowMetadataError(
                f"{where}no metadata key {key!r} for the row (keys: {listed or 'none'}); "
                "give one of these keys or the row itself"
            )
        if len({str(v) for v in hits.values()}) > 1:
            raise RowMetadataError(
                f"{where}metadata key {key!r} is ambiguous ({', '.join(sorted(hits))}); give the full path"
            )
        value = next(iter(hits.values()))
    row = "" if value is None else str(value).strip()
    if not row:
        raise RowMetadataError(f"{where}metadata key {key!r} is empty; give the row another way")
    return row
