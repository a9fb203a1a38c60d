"""One recording's count: its stitched tracks placed in rows and in the world, then bunches and yield.

:func:`count_walk` takes what ``process`` wrote (the tracks table, with final ids and per-box depth) and
what it read beside the images (the row timeline, the GNSS track), gives every box the row its moment
belongs to and the robot's position at its stamp, and builds ``bunches.parquet`` and ``yield.parquet``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from agrisort_logs.count.bunches import BUNCHES_SCHEMA, COUNTED_COLUMNS, build_bunches
from agrisort_logs.count.depth import Intrinsics
from agrisort_logs.count.rowmap import GnssTrack, RowMap
from agrisort_logs.count.rows import RowTimeline
from agrisort_logs.count.sightings import CameraSide, merge_sightings, place_in_world
from agrisort_logs.count.yields import yield_table

__all__ = ["CountedBoxes", "WalkCount", "count_walk", "counted_boxes", "place_boxes"]

_ENCODED = ("image_topic", "state")  # the counted boxes' string columns that repeat a few values


@dataclass(frozen=True)
class WalkCount:
    """The counting stage's tables for one recording.

    Attributes:
        bunches: One row per counted bunch (:data:`~agrisort_logs.count.bunches.BUNCHES_SCHEMA`).
        yield_: One row per vineyard row (:data:`~agrisort_logs.count.yields.YIELD_SCHEMA`).
    """

    bunches: pa.Table
    yield_: pa.Table


class CountedBoxes:
    """The boxes of a tracks table that counting reads, gathered batch by batch as the table goes by.

    Only the matched boxes and the columns :func:`count_walk` uses are kept (about half the table), so
    ``process`` gathers them from the batches it writes to tracks.parquet instead of reading the file back:
    the same rows, never the coasting ones or the other columns. The image topic and the state are kept
    dictionary-encoded (4 bytes a box, not the topic's name and "matched" again on every box: 41 bytes a
    box less, 20 MB an hour of recording); counting reads them as they are.

    Args:
        schema: The tracks table's schema.
    """

    def __init__(self, schema: pa.Schema) -> None:
        self.columns = [c for c in schema.names if c in COUNTED_COLUMNS]
        """The columns kept: those of the schema that counting reads."""
        self._encoded = [
            c for c in _ENCODED if c in self.columns and pa.types.is_string(schema.field(c).type)
        ]
        self._schema = pa.schema(
            [
                pa.field(c, pa.dictionary(pa.int32(), pa.string())) if c in self._encoded else schema.field(c)
                for c in self.columns
            ]
        )
        self._batches: list[pa.RecordBatch] = []

    def add(self, batch: pa.RecordBatch) -> None:
        """Keep a batch's matched boxes in the used columns."""
        b = batch.select(self.columns)
        if "state" in self.columns:
            b = b.filter(pc.equal(b.column("state"), "matched"))
        for name in self._encoded:
            i = b.schema.get_field_index(name)
            b = b.set_column(i, self._schema.field(name), pc.dictionary_encode(b.column(i)))
        self._batches.append(b)

    def table(self) -> pa.Table:
        """Every box kept so far, in order."""
        return pa.Table.from_batches(self._batches, schema=self._schema)


def counted_boxes(path: Path) -> pa.Table:
    """The boxes of a tracks.parquet that counting reads: the matched ones, in order, in the used columns.

    Only the columns :func:`count_walk` uses are read, row group by row group, so that the coasting
    boxes and the other columns (about half the table) are never held. The bunches counted from it are
    those counted from the whole table.

    Raises:
        OSError, pyarrow.ArrowException: The file cannot be read.
    """
    parquet = pq.ParquetFile(path)
    boxes = CountedBoxes(parquet.schema_arrow)
    for batch in parquet.iter_batches(columns=boxes.columns):
        boxes.add(batch)
    return boxes.table()


def place_boxes(tracks: pa.Table, timeline: RowTimeline, gnss: GnssTrack | None) -> pa.Table:
    """Give every box of a tracks table its row and the robot's position.

    Adds ``row_id`` (``timeline`` at the box's stamp, dictionary-encoded) and ``latitude``,
    ``longitude`` (``gnss`` at its stamp; null without GNSS, or where the fixes do not reach).
    """
    stamps = tracks.column("stamp_ns").to_numpy(zero_copy_only=False).astype(np.int64)
    codes, names = timeline.row_codes(stamps)  # dictionary-encoded: not a Python string per box
    row_id = pa.DictionaryArray.from_arrays(pa.array(codes, mask=codes < 0), pa.array(names, pa.string()))
    out = tracks.append_column("row_id", row_id)
    if gnss is not None and len(gnss):
        lat, lon = gnss.at(stamps)
    else:
        lat = lon = np.full(len(stamps), np.nan)
    for name, values in (("latitude", lat), ("longitude", lon)):
        arr = pa.array(values, pa.float64())
        out = out.append_column(name, pc.if_else(pc.is_nan(arr), pa.scalar(None, pa.float64()), arr))
    return out


def count_walk(
    tracks: pa.Table,
    *,
    recording: str,
    timeline: RowTimeline,
    gnss: GnssTrack | None = None,
    row_map: RowMap | None = None,
    gnss_tolerance_m: float = 3.0,
    merged_from: Mapping[str, Mapping[int, Sequence[int]]] | None = None,
    placing: tuple[str, Intrinsics, CameraSide] | None = None,
) -> WalkCount:
    """Count one recording's bunches per row.

    Args:
        tracks: The recording's tracks table (stitched ids), every camera.
        recording: Its name (the tables' ``recording`` column).
        timeline: Which row each moment belongs to.
        gnss: The robot's fixes, where the recording has them.
        row_map: Row lines: with ``gnss``, each bunch goes to the nearest row where it was best seen.
        gnss_tolerance_m: Farthest a position may be from a row line to be in that row.
        merged_from: Per image topic, final track id -> the tracklet ids stitched into it.
        placing: (image topic, its intrinsics, the side it looks to) of the camera whose bunches are
            placed in the world (with ``gnss`` and ``row_map``; its boxes need depth).

    Returns:
        The bunches and yield tables (each camera is a side; sides merge where their bunches were placed).
    """
    placed = place_boxes(tracks, timeline, gnss)
    topics = pc.unique(placed.column("image_topic")).to_pylist() if placed.num_rows else []
    parts = []
    for topic in sorted(t for t in topics if t is not None):
        one = len(topics) == 1  # every box is this camera's: no copy
        mine = placed if one else placed.filter(pc.equal(placed.column("image_topic"), topic))
        part = build_bunches(
            mine,
            recording=recording,
            row_map=row_map if gnss is not None else None,
            gnss_tolerance_m=gnss_tolerance_m,
            side=topic,
            merged_from=(merged_from or {}).get(topic),
        )
        if placing is not None and placing[0] == topic and gnss is not None and row_map is not None:
            part = place_in_world(
                part,
                gnss=gnss,
                row_map=row_map,
                intrinsics=placing[1],
                camera_side=placing[2],
                tolerance_m=gnss_tolerance_m,
            )
        parts.append(part)
    bunches = merge_sightings(pa.concat_tables(parts)) if parts else BUNCHES_SCHEMA.empty_table()
    return WalkCount(bunches, yield_table(bunches, row_map))
