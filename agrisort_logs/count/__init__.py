"""The counting stage: each bunch counted once, assigned to its vineyard row, sized, summed per row.

- :mod:`~agrisort_logs.count.stitching` and :mod:`~agrisort_logs.count.held`: the offline stitching pass;
- :mod:`~agrisort_logs.count.rows` and :mod:`~agrisort_logs.count.rowmap`: which row a moment or a
  position belongs to (by file, time ranges, a row topic, or GNSS against a row map);
- :mod:`~agrisort_logs.count.depth`: depth frames, camera intrinsics, a box's distance and size;
- :mod:`~agrisort_logs.count.bunches` and :mod:`~agrisort_logs.count.yields`: bunches.parquet and
  yield.parquet.
"""

from agrisort_logs.count.bunches import (
    BUNCHES_SCHEMA,
    build_bunches,
    bunch_cameras,
    conform_bunches,
    read_bunches,
)
from agrisort_logs.count.depth import (
    DEPTH_ENCODINGS,
    DepthBuffer,
    Intrinsics,
    box_depth_m,
    box_size_cm,
    decode_depth,
)
from agrisort_logs.count.errors import (
    BunchesFileError,
    BunchesTableError,
    CameraInfoError,
    DepthEncodingError,
    DepthFrameError,
    RowMapError,
    RowMetadataError,
    RowRangesError,
    TracksTableError,
)
from agrisort_logs.count.held import HeldFrame, HeldTracks
from agrisort_logs.count.rowmap import DEFAULT_MAX_GAP_NS, GnssTrack, RowMap
from agrisort_logs.count.rows import ROWS_CSV_COLUMNS, RowTimeline, parse_time_ns, row_from_metadata
from agrisort_logs.count.stitching import stitch_rows
from agrisort_logs.count.walk import CountedBoxes, WalkCount, count_walk, counted_boxes, place_boxes
from agrisort_logs.count.yields import (
    METADATA_SETTINGS,
    METADATA_VERSION,
    YIELD_SCHEMA,
    write_table,
    yield_json,
    yield_markdown,
    yield_records,
    yield_table,
)

__all__ = [
    "BUNCHES_SCHEMA",
    "DEFAULT_MAX_GAP_NS",
    "DEPTH_ENCODINGS",
    "METADATA_SETTINGS",
    "METADATA_VERSION",
    "ROWS_CSV_COLUMNS",
    "YIELD_SCHEMA",
    "BunchesFileError",
    "BunchesTableError",
    "CameraInfoError",
    "CountedBoxes",
    "DepthBuffer",
    "DepthEncodingError",
    "DepthFrameError",
    "GnssTrack",
    "HeldFrame",
    "HeldTracks",
    "Intrinsics",
    "RowMap",
    "RowMapError",
    "RowMetadataError",
    "RowRangesError",
    "RowTimeline",
    "TracksTableError",
    "WalkCount",
    "box_depth_m",
    "box_size_cm",
    "build_bunches",
    "bunch_cameras",
    "conform_bunches",
    "count_walk",
    "counted_boxes",
    "decode_depth",
    "parse_time_ns",
    "place_boxes",
    "read_bunches",
    "row_from_metadata",
    "stitch_rows",
    "write_table",
    "yield_json",
    "yield_markdown",
    "yield_records",
    "yield_table",
]
