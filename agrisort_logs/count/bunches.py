"""Counted bunches: one row per final track that was matched at least once, from a tracks table.

:func:`build_bunches` turns a recording's ``tracks.parquet`` rows (one per box per frame, ids already
stitched) into ``bunches.parquet`` rows (one per bunch); :func:`read_bunches` reads such a file back
(:func:`agrisort_logs.count.yields.write_table` writes one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from numpy.typing import NDArray

from agrisort_logs.count.errors import BunchesFileError, BunchesTableError, TracksTableError
from agrisort_logs.count.groups import distinct_per_group, group_best, group_median, spanned_rows
from agrisort_logs.finite import finite_table

if TYPE_CHECKING:
    from agrisort_logs.count.rowmap import RowMap

__all__ = [
    "BUNCHES_SCHEMA",
    "COUNTED_COLUMNS",
    "build_bunches",
    "bunch_cameras",
    "conform_bunches",
    "read_bunches",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_F32 = pa.float32()
BUNCHES_SCHEMA = pa.schema(
    [
        pa.field("recording", pa.string()),
        pa.field("image_topic", pa.string()),
        pa.field("row_id", pa.string()),
        pa.field("rows_spanned", pa.list_(pa.string())),
        pa.field("spans_rows", pa.bool_()),
        pa.field("track_id", pa.int64()),
        pa.field("first_stamp_ns", pa.int64()),
        pa.field("last_stamp_ns", pa.int64()),
        pa.field("frames_seen", pa.int64()),
        pa.field("mean_score", _F32),
        pa.field("best_frame_index", pa.int64()),
        pa.field("best_stamp_ns", pa.int64()),
        pa.field("best_x", _F32),
        pa.field("best_y", _F32),
        pa.field("best_w", _F32),
        pa.field("best_h", _F32),
        pa.field("row_x", _F32),
        pa.field("row_y", _F32),
        pa.field("latitude", pa.float64()),
        pa.field("longitude", pa.float64()),
        pa.field("distance_m", _F32),
        pa.field("width_cm", _F32),
        pa.field("height_cm", _F32),
        pa.field("merged_from", pa.list_(pa.int64())),
        pa.field("side", pa.string()),
        pa.field("along_m", pa.float64()),
        pa.field("up_m", pa.float64()),
        pa.field("same_as", pa.string()),
    ]
)
"""bunches.parquet: one row per counted bunch (a final track id with at least one ``matched`` box).

Every statistic is over the track's matched boxes (coasting boxes are predictions, not sightings):
``first_stamp_ns``/``last_stamp_ns`` the first and last; ``frames_seen`` the distinct frames; ``mean_score``
their mean score; ``best_*`` the highest-score box (the earliest on a tie; x, y, w, h in pixels, top-left);
``row_x``, ``row_y`` the median row-frame box centre; ``distance_m``, ``width_cm``, ``height_cm`` the medians
of the boxes that have a depth. ``row_id`` is the row where the bunch was best seen; ``rows_spanned`` the
distinct rows of its boxes in the order first seen and ``spans_rows`` whether there are several.
``latitude``/``longitude`` are the robot's position at the best box; ``merged_from`` the stitched tracklet
ids; ``side`` the camera side (the image topic unless named). ``along_m``/``up_m`` place the bunch in the
world (metres along its row line, and above the camera's axis), where GNSS, a row map, depth and the
camera's side allow (:mod:`agrisort_logs.count.sightings`); ``same_as`` names the sighting
(``recording/side/track_id``) that this one is, seen again from another side or pass, and is not
counted again. Missing data is null, never zero."""

_REQUIRED: dict[str, pa.DataType] = {
    "image_topic": pa.string(),
    "frame_index": pa.int64(),
    "stamp_ns": pa.int64(),
    "track_id": pa.int64(),
    "x": pa.float64(),
    "y": pa.float64(),
    "w": pa.float64(),
    "h": pa.float64(),
    "score": pa.float64(),
    "state": pa.string(),
    "row_x": pa.float64(),
    "row_y": pa.float64(),
}
_OPTIONAL: dict[str, pa.DataType] = {
    "row_id": pa.string(),
    "latitude": pa.float64(),
    "longitude": pa.float64(),
    "depth_m": pa.float64(),
    "width_cm": pa.float64(),
    "height_cm": pa.float64(),
}
_WORLD = ("along_m", "up_m", "same_as")
COUNTED_COLUMNS = (*_REQUIRED, *_OPTIONAL)  # the tracks table's columns that counting reads
_NOT_NULL = ("image_topic", "frame_index", "stamp_ns", "track_id", "score", "state")


def _cast(column: pa.ChunkedArray, name: str, kind: pa.DataType, error: type[Exception]) -> pa.ChunkedArray:
    try:
        return column.cast(kind)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as err:
        raise error(f"column {name} holds {column.type}, expected {kind}") from err


def _tracks_column(tracks: pa.Table, name: str, kind: pa.DataType) -> pa.ChunkedArray:
    """A tracks table's column as ``kind``; a float column stays as it is (:func:`_floats` widens it)."""
    column = tracks.column(name)
    if pa.types.is_floating(column.type) and pa.types.is_floating(kind):
        return column  # no float64 copy of every float32 column here
    if pa.types.is_dictionary(column.type) and column.type.value_type == kind:
        return column  # dictionary-encoded strings (CountedBoxes): read as they are, not decoded
    return _cast(column, name, kind, TracksTableError)


def _matched_columns(tracks: pa.Table) -> dict[str, pa.ChunkedArray]:
    """The columns used, cast, restricted to matched boxes; an absent optional column is all-null."""
    missing = [name for name in _REQUIRED if name not in tracks.column_names]
    if missing:
        raise TracksTableError(
            f"the tracks table lacks column(s) {', '.join(missing)}; give a tracks.parquet written by "
            "agrisort-logs process"
        )
    cols = {name: _tracks_column(tracks, name, kind) for name, kind in _REQUIRED.items()}
    for name in _NOT_NULL:
        if cols[name].null_count:
            raise TracksTableError(f"column {name} of the tracks table has {cols[name].null_count} null(s)")
    n = tracks.num_rows
    for name, kind in _OPTIONAL.items():
        if name in tracks.column_names:
            cols[name] = _tracks_column(tracks, name, kind)
        else:
            cols[name] = pa.chunked_array([pa.nulls(n, kind)], type=kind)
    keep = pc.equal(cols["state"], "matched")
    if n and pc.all(keep).as_py():  # only matched boxes (what process gives): nothing to copy
        return cols
    return {name: col.filter(keep) for name, col in cols.items()}


def _floats(col: pa.ChunkedArray) -> FloatArray:
    """float64 values with NaN for nulls."""
    return np.asarray(col.to_numpy(), dtype=np.float64)


def _ints(col: pa.ChunkedArray) -> IntArray:
    return np.asarray(col.to_numpy(), dtype=np.int64)


def _box_rows(
    cols: dict[str, pa.ChunkedArray], row_map: RowMap | None, tolerance_m: float
) -> tuple[IntArray, list[str], FloatArray, FloatArray]:
    """Each box's row (the row map's at its position where both are known, else its row_id), lat, lon.

    The rows come as codes into a list of names (-1: none), not as one Python string per box.
    """
    encoded = cols["row_id"].combine_chunks().dictionary_encode()
    codes = np.asarray(encoded.indices.fill_null(-1).to_numpy(zero_copy_only=False), np.int64)
    names: list[str] = encoded.dictionary.to_pylist()
    lat, lon = _floats(cols["latitude"]), _floats(cols["longitude"])
    known = np.flatnonzero(~np.isnan(lat) & ~np.isnan(lon))
    if row_map is not None and len(known):
        assigned, _, _ = row_map.assign(lat[known], lon[known], tolerance_m)
        code_of = {name: i for i, name in enumerate(names)}
        for name in assigned:
            if name is not None and name not in code_of:
                code_of[name] = len(names)
                names.append(name)
        codes[known] = [-1 if name is None else code_of[name] for name in assigned]
    return codes, names, lat, lon


def _f32(values: FloatArray) -> pa.Array:
    return pa.array(values.astype(np.float32), type=_F32, mask=np.isnan(values))


def _f64(values: FloatArray) -> pa.Array:
    return pa.array(values, type=pa.float64(), mask=np.isnan(values))


def build_bunches(
    tracks: pa.Table,
    *,
    recording: str,
    row_map: RowMap | None = None,
    gnss_tolerance_m: float = 3.0,
    side: str | None = None,
    merged_from: Mapping[int, Sequence[int]] | None = None,
) -> pa.Table:
    """Count the bunches of one recording's tracks: one row per final track id with a matched box.

    A track is one bunch per camera: rows are grouped by (``image_topic``, ``track_id``). A box's row is
    ``row_map.assign`` at its ``latitude``/``longitude`` when a row map is given and the box has both
    (None past ``gnss_tolerance_m`` from every row: the headland), else its ``row_id``. The bunch's
    ``row_id`` is its best box's row; when that is unknown, the row of its highest-score box that has one
    (null when none has). The per-box columns ``row_id``, ``latitude``, ``longitude``, ``depth_m``,
    ``width_cm`` and ``height_cm`` may be absent (read as all-null); NaN is read as null too.

    Args:
        tracks: A tracks table (:data:`agrisort_logs.write.tables.TRACKS_SCHEMA` columns, ids stitched,
            plus any of the per-box columns above), of one recording.
        recording: Every row's ``recording`` value (the table's own ``recording`` column is not read).
        row_map: Row lines to place boxes by position; None uses the tables' ``row_id`` only.
        gnss_tolerance_m: Farthest a position may be from a row line to be in that row, in metres.
        side: Every row's ``side``; None gives each bunch its image topic.
        merged_from: Final track id -> the tracklet ids stitched into it (written sorted); ids absent
            from it, or all ids when None, get an empty list. It applies to every camera of the table.

    Returns:
        A :data:`BUNCHES_SCHEMA` table, sorted by image topic, first stamp and track id.

    Raises:
        TracksTableError: A required column is missing, has nulls, or has a type that cannot be cast.
    """
    cols = _matched_columns(tracks)
    n_boxes = len(cols["track_id"])
    if n_boxes == 0:
        return BUNCHES_SCHEMA.empty_table()
    topics_enc = cols["image_topic"].combine_chunks().dictionary_encode()
    topic_code = np.asarray(topics_enc.indices.to_numpy(), dtype=np.int64)
    topic_names: list[str] = topics_enc.dictionary.to_pylist()
    tid, stamp, frame = _ints(cols["track_id"]), _ints(cols["stamp_ns"]), _ints(cols["frame_index"])
    order = np.lexsort((frame, stamp, tid, topic_code))
    topic_code, tid, stamp, frame = topic_code[order], tid[order], stamp[order], frame[order]
    new = np.ones(n_boxes, dtype=bool)
    new[1:] = (topic_code[1:] != topic_code[:-1]) | (tid[1:] != tid[:-1])
    starts = np.flatnonzero(new)
    g = np.cumsum(new) - 1
    n = len(starts)
    ends = np.append(starts[1:], n_boxes) - 1

    score = _floats(cols["score"])[order]
    box_rows, names, lat, lon = _box_rows(cols, row_map, gnss_tolerance_m)  # in table order (lat, lon too)
    rows = box_rows[order]
    del box_rows  # the per-box arrays of an hour's recording are tens of MB: each goes when it is done
    best = group_best(g, score, n, np.ones(n_boxes, dtype=bool))
    has_row = rows >= 0
    best_with_row = group_best(g, score, n, has_row)

    spanned = spanned_rows(g, rows, names, n)
    best_row = rows[best]
    with_row = np.where(best_with_row >= 0, rows[np.maximum(best_with_row, 0)], -1)
    row_id = [
        names[r] if r >= 0 else (names[w] if w >= 0 else None)
        for r, w in zip(best_row.tolist(), with_row.tolist(), strict=True)
    ]
    frames_per_group = distinct_per_group(g, frame, n)
    scored = ~np.isnan(score)
    counted = np.bincount(g, weights=scored, minlength=n)
    mean_score = np.divide(
        np.bincount(g, weights=np.where(scored, score, 0.0), minlength=n),
        counted,
        out=np.full(n, np.nan),
        where=counted > 0,
    )
    del scored
    track_ids = tid[starts]
    merged = merged_from or {}
    box = {k: _floats(cols[k])[order[best]] for k in ("x", "y", "w", "h")}

    def median(name: str) -> pa.Array:
        return _f32(group_median(g, _floats(cols[name])[order], n))

    topic = [topic_names[c] for c in topic_code[starts].tolist()]
    table = pa.Table.from_arrays(
        [
            pa.array([recording] * n, type=pa.string()),
            pa.array(topic, type=pa.string()),
            pa.array(row_id, type=pa.string()),
            pa.array(spanned, type=pa.list_(pa.string())),
            pa.array([len(s) > 1 for s in spanned], type=pa.bool_()),
            pa.array(track_ids, type=pa.int64()),
            pa.array(stamp[starts], type=pa.int64()),
            pa.array(stamp[ends], type=pa.int64()),
            pa.array(frames_per_group, type=pa.int64()),
            _f32(mean_score),
            pa.array(frame[best], type=pa.int64()),
            pa.array(stamp[best], type=pa.int64()),
            *(_f32(box[k]) for k in ("x", "y", "w", "h")),
            median("row_x"),
            median("row_y"),
            _f64(lat[order[best]]),
            _f64(lon[order[best]]),
            median("depth_m"),
            median("width_cm"),
            median("height_cm"),
            pa.array(
                [sorted(int(t) for t in merged.get(int(i), ())) for i in track_ids.tolist()],
                type=pa.list_(pa.int64()),
            ),
            pa.array([side] * n if side is not None else topic, type=pa.string()),
            pa.nulls(n, pa.float64()),
            pa.nulls(n, pa.float64()),
            pa.nulls(n, pa.string()),
        ],
        schema=BUNCHES_SCHEMA,
    )
    return table.sort_by(
        [("image_topic", "ascending"), ("first_stamp_ns", "ascending"), ("track_id", "ascending")]
    )


def bunch_cameras(table: pa.Table) -> set[tuple[str | None, str | None]]:
    """The distinct (recording, image topic) pairs of a bunches table."""
    recordings, topics = table.column("recording").to_pylist(), table.column("image_topic").to_pylist()
    return set(zip(recordings, topics, strict=True))


def conform_bunches(table: pa.Table) -> pa.Table:
    """``table`` with exactly the :data:`BUNCHES_SCHEMA` columns, in order and of its types.

    Extra columns are dropped; the file metadata is dropped too.

    Raises:
        BunchesTableError: A column is missing or cannot be cast to its type.
    """
    for name in _WORLD:  # written since the world positions: older tables read as not placed
        if name not in table.column_names:
            table = table.append_column(
                BUNCHES_SCHEMA.field(name), pa.nulls(table.num_rows, BUNCHES_SCHEMA.field(name).type)
            )
    missing = [name for name in BUNCHES_SCHEMA.names if name not in table.column_names]
    if missing:
        raise BunchesTableError(
            f"not a bunches table: it lacks column(s) {', '.join(missing)}; process the recording again"
        )
    cols = [_cast(table.column(f.name), f.name, f.type, BunchesTableError) for f in BUNCHES_SCHEMA]
    return pa.Table.from_arrays(cols, schema=BUNCHES_SCHEMA)


def read_bunches(path: Path) -> pa.Table:
    """Read a ``bunches.parquet`` as a :data:`BUNCHES_SCHEMA` table.

    Raises:
        BunchesFileError: The file is missing, not Parquet, or not a bunches table.
    """
    if not path.is_file():
        raise BunchesFileError(f"{path}: no such file; process the recording first (agrisort-logs process)")
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise BunchesFileError(
            f"{path}: cannot read as Parquet ({err}); process the recording again"
        ) from err
    try:
        return conform_bunches(finite_table(table))
    except BunchesTableError as err:
        raise BunchesFileError(f"{path}: {err}") from err
