"""One bunch seen from both sides or on two passes counts once: world positions and the merge."""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from pyproj import Transformer

from agrisort_logs.count import BUNCHES_SCHEMA, GnssTrack, Intrinsics, RowMap, yield_table
from agrisort_logs.count.sightings import merge_sightings, place_in_world

LAT0, LON0 = 46.0683, 11.1236
TO_GEO = Transformer.from_crs(
    f"+proj=aeqd +lat_0={LAT0} +lon_0={LON0} +datum=WGS84 +units=m", "EPSG:4326", always_xy=True
)
INTR = Intrinsics(fx=800.0, fy=800.0, cx=640.0, cy=360.0, width=1280, height=720)


def _row_map() -> RowMap:
    line = [TO_GEO.transform(x, 0.0) for x in (0.0, 50.0)]  # row "1" runs east for 50 m
    return RowMap({"1": [line]})


def _gnss(y: float, east: bool) -> GnssTrack:
    """The robot driving along the row at 1 m/s, ``y`` m north of it, from x 0 to 50 (or back)."""
    t = np.arange(0, 51)
    x = t.astype(float) if east else 50.0 - t
    lon, lat = TO_GEO.transform(x, np.full(len(t), y))
    return GnssTrack(t * 1_000_000_000, np.asarray(lat), np.asarray(lon))


def _bunch(track_id: int, stamp_s: float, u: float, v: float, depth: float, **over: Any) -> dict[str, Any]:
    row: dict[str, Any] = {name: None for name in BUNCHES_SCHEMA.names}
    row.update(
        recording="rec",
        image_topic="/cam",
        row_id="1",
        rows_spanned=["1"],
        spans_rows=False,
        track_id=track_id,
        first_stamp_ns=int(stamp_s * 1e9),
        last_stamp_ns=int(stamp_s * 1e9),
        frames_seen=3,
        mean_score=0.9,
        best_frame_index=0,
        best_stamp_ns=int(stamp_s * 1e9),
        best_x=u - 40,
        best_y=v - 50,
        best_w=80.0,
        best_h=100.0,
        distance_m=depth,
        merged_from=[],
        side="/cam",
    )
    row.update(over)
    return row


def _table(rows: list[dict[str, Any]]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=BUNCHES_SCHEMA)


@pytest.mark.parametrize(
    ("east", "side", "u", "expected"),
    [
        pytest.param(True, "left", 640.0, 10.0, id="on-the-axis"),
        pytest.param(True, "left", 840.0, 10.25, id="left-camera-driving-east-image-right-is-ahead"),
        pytest.param(True, "right", 840.0, 9.75, id="right-camera-driving-east-image-right-is-behind"),
        pytest.param(False, "left", 840.0, 39.75, id="left-camera-driving-back"),
    ],
)
def test_place_in_world(east: bool, side: str, u: float, expected: float) -> None:
    # at t = 10 s the robot is at x 10 (east) or 40 (back); the bunch 1 m away, 200 px right of the axis
    out = place_in_world(
        _table([_bunch(1, 10.0, u, 200.0, 1.0)]),
        gnss=_gnss(-1.0 if side == "left" else 1.0, east),
        row_map=_row_map(),
        intrinsics=INTR,
        camera_side="left" if side == "left" else "right",
    )
    (r,) = out.to_pylist()
    assert r["along_m"] == pytest.approx(expected, abs=0.01)
    assert r["up_m"] == pytest.approx((360 - 200) / 800, abs=1e-6)


def test_unplaced_without_depth_or_row() -> None:
    out = place_in_world(
        _table([_bunch(1, 10.0, 640, 360, None), _bunch(2, 10.0, 640, 360, 1.0, row_id="9")]),
        gnss=_gnss(-1.0, True),
        row_map=_row_map(),
        intrinsics=INTR,
        camera_side="left",
    )
    assert [r["along_m"] for r in out.to_pylist()] == [None, None]


def _placed(recording: str, along: list[float], up: float = 0.0) -> list[dict[str, Any]]:
    return [
        _bunch(i + 1, 1.0, 640, 360, 1.0, recording=recording, along_m=a, up_m=up)
        for i, a in enumerate(along)
    ]


def test_two_passes_count_once() -> None:
    a = _placed("pass1", [1.0, 2.0, 3.0, 4.0])
    b = _placed("pass2", [1.05, 2.1, 3.02, 6.0])  # the first three seen again, one only now
    merged = merge_sightings(_table(a + b))
    same = {(r["recording"], r["track_id"]): r["same_as"] for r in merged.to_pylist()}
    assert same == {
        ("pass1", 1): None,
        ("pass1", 2): None,
        ("pass1", 3): None,
        ("pass1", 4): None,
        ("pass2", 1): "pass1//cam/1",
        ("pass2", 2): "pass1//cam/2",
        ("pass2", 3): "pass1//cam/3",
        ("pass2", 4): None,
    }
    (row,) = yield_table(merged).to_pylist()
    assert row["bunches"] == 5 and row["sides_merged"] is True


def test_heights_must_agree_and_one_side_never_merges_itself() -> None:
    a = _placed("pass1", [1.0, 1.05])  # two bunches of one side, side by side: the tracker told them apart
    b = _placed("pass2", [1.0], up=0.5)  # same place along the row, half a metre higher: another bunch
    merged = merge_sightings(_table(a + b))
    assert [r["same_as"] for r in merged.to_pylist()] == [None, None, None]


def test_unplaced_passes_are_added_and_flagged() -> None:
    a = [_bunch(i, 1.0, 640, 360, 1.0, recording="pass1") for i in (1, 2)]
    b = [_bunch(i, 1.0, 640, 360, 1.0, recording="pass2") for i in (1, 2)]
    (row,) = yield_table(merge_sightings(_table(a + b))).to_pylist()
    assert row["bunches"] == 4 and row["sides_merged"] is False
