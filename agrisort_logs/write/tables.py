"""Parquet tables for analysts: tracks, detections and camera motion, streamed in row groups.

``tracks.parquet`` and ``detections.parquet`` hold one row per box per frame, ``motion.parquet`` one row per
tracked frame with the camera's motion from the previous frame (the counting stage chains it into a row
frame). :class:`TrackTables` writes the three for one run.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from agrisort_logs.errors import OutputError
from agrisort_logs.files import temp_beside
from agrisort_logs.finite import finite_table
from tracker import RowFrame, Tracks
from tracker.boxes import xyxy_to_xywh

__all__ = [
    "DETECTIONS_SCHEMA",
    "MOTION_SCHEMA",
    "MOTION_TERMS",
    "TRACKS_SCHEMA",
    "TableWriter",
    "TrackTables",
]

_BOX = [
    pa.field("x", pa.float32()),
    pa.field("y", pa.float32()),
    pa.field("w", pa.float32()),
    pa.field("h", pa.float32()),
    pa.field("score", pa.float32()),
]
_KEY = [
    pa.field("recording", pa.string()),
    pa.field("image_topic", pa.string()),
    pa.field("frame_index", pa.int64()),
    pa.field("stamp_ns", pa.int64()),
]
TRACKS_SCHEMA = pa.schema(
    [
        *_KEY,
        pa.field("track_id", pa.int64()),
        *_BOX,
        pa.field("state", pa.string()),
        pa.field("row_x", pa.float32()),
        pa.field("row_y", pa.float32()),
        pa.field("depth_m", pa.float32()),
        pa.field("width_cm", pa.float32()),
        pa.field("height_cm", pa.float32()),
    ]
)
"""tracks.parquet: x, y, w, h in pixels with a top-left origin; state is ``matched`` or ``coasting``; row_x,
row_y: the box centre in the row frame (the camera's first frame's pixels, through the chained motion);
depth_m: the median valid depth in the box's centre (metres), width_cm, height_cm: the box's size at that
depth through the pinhole model; null without a depth topic, or where the depth is invalid."""
DETECTIONS_SCHEMA = pa.schema([*_KEY, *_BOX, pa.field("class_id", pa.string())])
"""detections.parquet: the detections the tracker was given."""
MOTION_TERMS = tuple(f"m{r}{c}" for r in range(3) for c in range(3))
"""The nine terms of the 3x3 previous->current transform, row by row (an affine's last row is 0, 0, 1)."""
MOTION_SCHEMA = pa.schema(
    [
        *_KEY,
        *(pa.field(name, pa.float64()) for name in MOTION_TERMS),
        pa.field("ok", pa.bool_()),
        pa.field("source", pa.string()),
        pa.field("reason", pa.string()),
        pa.field("inliers", pa.int32()),
    ]
)
"""motion.parquet: per tracked frame, the camera motion applied to the tracks, in full-resolution pixels:
``[x', y', 1] ~ M [x, y, 1]`` maps the previous frame's pixels to this frame's. ``ok`` is False where the
estimate failed; ``source`` is ``estimate``, ``given``, ``fallback-last``, ``fallback-identity`` or ``none``
(no image); ``reason`` says why an estimate failed; ``inliers`` counts the points the fit kept."""


class TableWriter:
    """Appends rows and writes them as Parquet row groups; the file appears at ``commit``.

    Args:
        path: Final path.
        schema: The table's schema.
        rows_per_group: Rows buffered before a row group is written (bounds memory).

    Attributes:
        keep: Called with every batch as it is written (None: nothing is told), for a reader of the rows
            that would otherwise read the file back.
    """

    def __init__(self, path: Path, schema: pa.Schema, rows_per_group: int = 16384) -> None:
        self.path = path
        self.schema = schema
        self.keep: Callable[[pa.RecordBatch], None] | None = None
        self.rows = 0
        self._limit = rows_per_group
        self._cols: dict[str, list[Any]] = {name: [] for name in schema.names}
        self.tmp = temp_beside(path)
        try:
            self._writer: pq.ParquetWriter | None = pq.ParquetWriter(self.tmp, schema, compression="zstd")
        except (OSError, pa.ArrowException) as err:
            self.tmp.unlink(missing_ok=True)
            raise OutputError(f"{path}: cannot write ({err})") from err

    def append(self, **columns: list[Any]) -> None:
        """Append rows given column by column (equal lengths; every schema column)."""
        n = -1
        for name in self.schema.names:
            values = columns[name]
            if n >= 0 and len(values) != n:
                raise OutputError(f"{self.path}: column {name} has {len(values)} values, expected {n}")
            n = len(values)
            self._cols[name].extend(values)
        self.rows += max(n, 0)
        if len(self._cols[self.schema.names[0]]) >= self._limit:
            self._flush()

    def _flush(self) -> None:
        if self._writer is None or not self._cols[self.schema.names[0]]:
            return
        batch = finite_table(pa.RecordBatch.from_pydict(self._cols, schema=self.schema))
        self._writer.write_batch(batch)
        if self.keep is not None:
            self.keep(batch)
        self._cols = {name: [] for name in self.schema.names}

    def commit(self) -> None:
        """Write what is buffered, close, and move the file to its final name.

        Raises:
            OutputError: The file cannot be written.
        """
        try:
            self._flush()
            if self._writer is not None:
                self._writer.close()
                self._writer = None
            os.replace(self.tmp, self.path)
        except (OSError, pa.ArrowException) as err:
            self.abort()
            raise OutputError(f"{self.path}: cannot write ({err}); check free space and permissions") from err

    def abort(self) -> None:
        """Drop the partial file."""
        if self._writer is not None:
            with contextlib.suppress(OSError, pa.ArrowException):
                self._writer.close()
            self._writer = None
        self.tmp.unlink(missing_ok=True)


class TrackTables:
    """The Parquet tables of one run: ``tracks.parquet``, ``detections.parquet`` and ``motion.parquet``.

    Args:
        out_dir: The folder the three files go into.
        recording: The value of every row's ``recording`` column.
    """

    def __init__(self, out_dir: Path, recording: str) -> None:
        self.recording = recording
        self.tracks = TableWriter(out_dir / "tracks.parquet", TRACKS_SCHEMA)
        self.detections = TableWriter(out_dir / "detections.parquet", DETECTIONS_SCHEMA)
        # one row a frame, of Python values until written: a row group every 2048 frames (about a minute)
        self.motion = TableWriter(out_dir / "motion.parquet", MOTION_SCHEMA, rows_per_group=2048)

    @property
    def writers(self) -> list[TableWriter]:
        """The three table writers."""
        return [self.tracks, self.detections, self.motion]

    def add_tracks(
        self,
        image_topic: str,
        frame_index: int,
        stamp_ns: int,
        tracks: Tracks,
        earlier: dict[int, tuple[int, int]],
        row: RowFrame,
        sizes: NDArray[np.float32] | None = None,
    ) -> int:
        """Add one frame's track rows and its backfilled boxes; returns how many.

        Args:
            image_topic: The camera.
            frame_index: The frame's index in image order.
            stamp_ns: Its header stamp.
            tracks: What the tracker reported for it (its ids final).
            earlier: (frame index, stamp) of each earlier tracker frame index, for the backfilled boxes
                (a box whose frame is no longer known is left out).
            row: The camera's row frame, up to this frame (for row_x, row_y).
            sizes: (M, 3) depth_m, width_cm, height_cm of each reported track, NaN where unknown (None: no
                depth; backfilled boxes have none).
        """
        n = len(tracks)
        size = np.full((n, 3), np.nan, np.float32) if sizes is None else np.asarray(sizes, np.float32)
        depth: list[float | None] = [None if np.isnan(v) else float(v) for v in size[:, 0]]
        width: list[float | None] = [None if np.isnan(v) else float(v) for v in size[:, 1]]
        height: list[float | None] = [None if np.isnan(v) else float(v) for v in size[:, 2]]
        xywh = xyxy_to_xywh(tracks.boxes)
        placed = row.to_row(tracks.frame_index, tracks.boxes)
        rx, ry = placed[:, 0].tolist(), placed[:, 1].tolist()
        fi = [frame_index] * n
        st = [stamp_ns] * n
        ids = tracks.ids.tolist()
        xs, ys, ws, hs = (xywh[:, k].tolist() for k in range(4))
        sc = np.where(tracks.coasting, 0.0, tracks.scores).tolist()
        state = ["coasting" if c else "matched" for c in tracks.coasting.tolist()]
        for bf in tracks.backfill:
            where = earlier.get(bf.frame_index)
            if where is None:
                continue
            box = xyxy_to_xywh(bf.box.reshape(1, 4))[0]
            rxy = row.to_row(bf.frame_index, bf.box)[0]
            rx.append(float(rxy[0]))
            ry.append(float(rxy[1]))
            fi.append(where[0])
            st.append(where[1])
            ids.append(bf.track_id)
            xs.append(float(box[0]))
            ys.append(float(box[1]))
            ws.append(float(box[2]))
            hs.append(float(box[3]))
            sc.append(bf.score)
            state.append("matched")
            depth.append(None)
            width.append(None)
            height.append(None)
        m = len(ids)
        self.tracks.append(
            recording=[self.recording] * m,
            image_topic=[image_topic] * m,
            frame_index=fi,
            stamp_ns=st,
            track_id=ids,
            x=xs,
            y=ys,
            w=ws,
            h=hs,
            score=sc,
            state=state,
            row_x=rx,
            row_y=ry,
            depth_m=depth,
            width_cm=width,
            height_cm=height,
        )
        return m

    def add_detections(
        self,
        image_topic: str,
        frame_index: int,
        stamp_ns: int,
        detections: tuple[NDArray[np.float64], NDArray[np.float64], list[str]],
    ) -> None:
        """Add one frame's detections rows."""
        boxes, scores, class_ids = detections
        k = len(scores)
        if k:
            d = xyxy_to_xywh(boxes)
            self.detections.append(
                recording=[self.recording] * k,
                image_topic=[image_topic] * k,
                frame_index=[frame_index] * k,
                stamp_ns=[stamp_ns] * k,
                x=d[:, 0].tolist(),
                y=d[:, 1].tolist(),
                w=d[:, 2].tolist(),
                h=d[:, 3].tolist(),
                score=scores.tolist(),
                class_id=list(class_ids) if len(class_ids) == k else ["grape"] * k,
            )

    def add_motion(self, image_topic: str, frame_index: int, stamp_ns: int, tracks: Tracks) -> None:
        """Add one frame's camera-motion row."""
        cam = tracks.motion
        terms = np.asarray(cam.matrix, dtype=np.float64).reshape(9).tolist()
        self.motion.append(
            recording=[self.recording],
            image_topic=[image_topic],
            frame_index=[frame_index],
            stamp_ns=[stamp_ns],
            **{name: [value] for name, value in zip(MOTION_TERMS, terms, strict=True)},
            ok=[bool(cam.ok)],
            source=[tracks.motion_source],
            reason=[cam.reason],
            inliers=[int(cam.inliers)],
        )

    def commit(self) -> None:
        """Write the three files (each appears whole, or not at all).

        Raises:
            OutputError: A file cannot be written.
        """
        for table in self.writers:
            table.commit()

    def abort(self) -> None:
        """Drop the partial files."""
        for table in self.writers:
            table.abort()
