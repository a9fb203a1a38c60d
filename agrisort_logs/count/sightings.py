"""One bunch seen from both sides of its row, or on two passes, counted once.

Where GNSS fixes, a row map, depth and the camera's side are known, every bunch gets a world position on
its row (:func:`place_in_world`): how far along the row line it hangs (the robot's position projected on
the line, plus the box centre's offset from the optical axis at the bunch's distance, forward or back
depending on the way the robot drives and the side the camera looks to) and how high above the camera's
axis. Sightings of one row from different recordings or cameras whose positions coincide within a
tolerance are one bunch (:func:`merge_sightings`, one global assignment per side added); the later ones
name the first in ``same_as`` and the yield table does not count them again.

A camera looking to the robot's left (camera x to the right of the image, z forward) sees the direction
of travel on the right of its image; one looking right sees it on the left.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from agrisort_logs.count.depth import Intrinsics
from agrisort_logs.count.rowmap import GnssTrack, RowMap
from tracker.lsap import linear_sum_assignment

__all__ = ["CAMERA_SIDES", "DEFAULT_MERGE_TOLERANCE_M", "CameraSide", "merge_sightings", "place_in_world"]

CameraSide = Literal["left", "right"]
CAMERA_SIDES: tuple[CameraSide, ...] = ("left", "right")
DEFAULT_MERGE_TOLERANCE_M = 0.15
"""Largest distance along the row (and in height) between two sightings of one bunch."""
_HEADING_S = 0.5  # the robot's direction of travel from its positions this long before and after


def place_in_world(
    bunches: pa.Table,
    *,
    gnss: GnssTrack,
    row_map: RowMap,
    intrinsics: Intrinsics,
    camera_side: CameraSide,
    tolerance_m: float = 3.0,
) -> pa.Table:
    """Fill ``along_m`` and ``up_m`` of one camera's bunches (null where a part is missing).

    Args:
        bunches: The camera's bunches (:data:`~agrisort_logs.count.bunches.BUNCHES_SCHEMA`).
        gnss: The robot's fixes.
        row_map: The row lines (the bunch's ``row_id`` names its line).
        intrinsics: The camera's, at the image size its boxes are in.
        camera_side: Which way the camera looks from the robot.
        tolerance_m: Farthest the robot may be from the row line for its position to be projected.

    Returns:
        The table with the two columns filled.
    """
    n = bunches.num_rows
    along = np.full(n, np.nan)
    up = np.full(n, np.nan)
    if n:
        col = bunches.column
        stamp = np.asarray(col("best_stamp_ns").to_pylist(), np.int64)
        dist = np.asarray([np.nan if v is None else v for v in col("distance_m").to_pylist()], np.float64)
        u = np.asarray(col("best_x").to_pylist(), np.float64) + np.asarray(col("best_w").to_pylist()) / 2
        v = np.asarray(col("best_y").to_pylist(), np.float64) + np.asarray(col("best_h").to_pylist()) / 2
        rows = col("row_id").to_pylist()
        dt = round(_HEADING_S * 1e9)
        at, before, after = (
            _along(gnss, row_map, rows, s, tolerance_m) for s in (stamp, stamp - dt, stamp + dt)
        )
        heading = np.sign(after - before)  # +1: driving the way the row line runs
        look = 1.0 if camera_side == "left" else -1.0
        offset = (u - intrinsics.cx) / intrinsics.fx * dist
        along = at + look * heading * offset
        along[heading == 0] = np.nan
        up = (intrinsics.cy - v) / intrinsics.fy * dist
    out = bunches
    for name, values in (("along_m", along), ("up_m", up)):
        i = out.schema.get_field_index(name)
        arr = pa.array([None if not np.isfinite(x) else float(x) for x in values], pa.float64())
        out = out.set_column(i, name, arr)
    return out


def _along(
    gnss: GnssTrack, row_map: RowMap, rows: list[str | None], stamps: NDArray[np.int64], tolerance_m: float
) -> NDArray[np.float64]:
    """The robot's distance along each bunch's row line at ``stamps`` (NaN: unknown or another row)."""
    lat, lon = gnss.at(stamps)
    ids, _, along = row_map.assign(lat, lon, tolerance_m)
    out = np.asarray(along, np.float64).copy()
    out[[got != want for got, want in zip(ids, rows, strict=True)]] = np.nan
    return out


def merge_sightings(bunches: pa.Table, tolerance_m: float = DEFAULT_MERGE_TOLERANCE_M) -> pa.Table:
    """Mark the sightings of a bunch already counted from another side or pass (``same_as``).

    Sides (recording, side) are taken in order; within each row, each side's placed bunches are matched
    to the bunches kept so far by one Hungarian assignment on their distance along the row (heights
    within the tolerance too); a match within ``tolerance_m`` names the kept one in ``same_as``, the others
    are kept. Bunches without a world position are always kept. One side's bunches never merge with
    each other (its tracker already told them apart).

    Returns:
        The table with ``same_as`` recomputed.
    """
    n = bunches.num_rows
    same: list[str | None] = [None] * n
    if n:
        col = {
            c: bunches.column(c).to_pylist()
            for c in ("recording", "side", "track_id", "row_id", "along_m", "up_m")
        }
        sides = sorted({(col["recording"][i] or "", col["side"][i] or "") for i in range(n)})
        kept: dict[str | None, list[int]] = {}
        for side in sides:
            mine = [
                i
                for i in range(n)
                if (col["recording"][i] or "", col["side"][i] or "") == side and col["along_m"][i] is not None
            ]
            for row in {col["row_id"][i] for i in mine}:
                new = [i for i in mine if col["row_id"][i] == row]
                old = kept.setdefault(row, [])
                if old:
                    a = np.array([[col["along_m"][i], col["up_m"][i] or 0.0] for i in new])
                    b = np.array([[col["along_m"][j], col["up_m"][j] or 0.0] for j in old])
                    cost = np.abs(a[:, None, 0] - b[None, :, 0])
                    far = (cost > tolerance_m) | (np.abs(a[:, None, 1] - b[None, :, 1]) > tolerance_m)
                    cost[far] = 1e9
                    r, c = linear_sum_assignment(cost)
                    for x, y in zip(r, c, strict=True):
                        if cost[x, y] < 1e9:
                            j = old[y]
                            same[new[x]] = f"{col['recording'][j]}/{col['side'][j]}/{col['track_id'][j]}"
                old.extend(i for i in new if same[i] is None)
    i = bunches.schema.get_field_index("same_as")
    return bunches.set_column(i, "same_as", pa.array(same, pa.string()))
