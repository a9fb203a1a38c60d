"""build_bunches: one row per counted bunch from a tracks table (with or without the per-box columns)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from pyproj import Geod

from agrisort_logs.count.bunches import BUNCHES_SCHEMA, build_bunches, conform_bunches, read_bunches
from agrisort_logs.count.errors import BunchesFileError, BunchesTableError, TracksTableError
from agrisort_logs.count.rowmap import RowMap
from agrisort_logs.write.tables import TRACKS_SCHEMA

PER_BOX = [
    pa.field("row_id", pa.string()),
    pa.field("latitude", pa.float64()),
    pa.field("longitude", pa.float64()),
    pa.field("depth_m", pa.float32()),
    pa.field("width_cm", pa.float32()),
    pa.field("height_cm", pa.float32()),
]
FULL_SCHEMA = pa.schema([*TRACKS_SCHEMA, *(f for f in PER_BOX if f.name not in TRACKS_SCHEMA.names)])
BARE_SCHEMA = pa.schema([f for f in TRACKS_SCHEMA if f.name not in {g.name for g in PER_BOX}])
"""tracks.parquet as written before the per-box columns."""
CAM = "/camera/color/image_raw"


def box(track_id: int, frame: int, score: float = 0.8, state: str = "matched", **over: Any) -> dict[str, Any]:
    """One tracks row; stamp = frame * 0.1 s, box and row position follow the frame."""
    row: dict[str, Any] = {
        "recording": "rec",
        "image_topic": CAM,
        "frame_index": frame,
        "stamp_ns": 1_000_000_000 + frame * 100_000_000,
        "track_id": track_id,
        "x": 10.0 * frame,
        "y": 20.0,
        "w": 30.0,
        "h": 40.0,
        "score": score if state == "matched" else 0.0,
        "state": state,
        "row_x": 100.0 + frame,
        "row_y": 50.0,
        "row_id": None,
        "latitude": None,
        "longitude": None,
        "depth_m": None,
        "width_cm": None,
        "height_cm": None,
    }
    row.update(over)
    return row


def table(rows: list[dict[str, Any]], schema: pa.Schema = FULL_SCHEMA) -> pa.Table:
    return pa.Table.from_pylist([{k: r[k] for k in schema.names} for r in rows], schema=schema)


def by_track(bunches: pa.Table) -> dict[int, dict[str, Any]]:
    return {r["track_id"]: r for r in bunches.to_pylist()}


def test_schema_is_pinned() -> None:
    expected = [
        ("recording", pa.string()),
        ("image_topic", pa.string()),
        ("row_id", pa.string()),
        ("rows_spanned", pa.list_(pa.string())),
        ("spans_rows", pa.bool_()),
        ("track_id", pa.int64()),
        ("first_stamp_ns", pa.int64()),
        ("last_stamp_ns", pa.int64()),
        ("frames_seen", pa.int64()),
        ("mean_score", pa.float32()),
        ("best_frame_index", pa.int64()),
        ("best_stamp_ns", pa.int64()),
        ("best_x", pa.float32()),
        ("best_y", pa.float32()),
        ("best_w", pa.float32()),
        ("best_h", pa.float32()),
        ("row_x", pa.float32()),
        ("row_y", pa.float32()),
        ("latitude", pa.float64()),
        ("longitude", pa.float64()),
        ("distance_m", pa.float32()),
        ("width_cm", pa.float32()),
        ("height_cm", pa.float32()),
        ("merged_from", pa.list_(pa.int64())),
        ("side", pa.string()),
        ("along_m", pa.float64()),
        ("up_m", pa.float64()),
        ("same_as", pa.string()),
    ]
    assert [(f.name, f.type) for f in BUNCHES_SCHEMA] == expected
    out = build_bunches(table([box(1, 0)]), recording="rec")
    assert out.schema == BUNCHES_SCHEMA


def test_one_row_per_track_with_a_matched_box() -> None:
    rows = [
        box(1, 0, 0.5),
        box(1, 1, state="coasting"),  # not a sighting: neither counted nor timed
        box(1, 2, 0.9),
        box(1, 3, 0.7),
        box(1, 9, state="coasting"),
        box(2, 4, state="coasting"),  # never matched: not a bunch
        box(3, 5, 0.6),
    ]
    out = by_track(build_bunches(table(rows), recording="walk-1"))
    assert sorted(out) == [1, 3]
    one = out[1]
    assert one["recording"] == "walk-1"
    assert one["frames_seen"] == 3
    assert one["first_stamp_ns"] == 1_000_000_000
    assert one["last_stamp_ns"] == 1_300_000_000
    assert one["mean_score"] == pytest.approx((0.5 + 0.9 + 0.7) / 3, rel=1e-6)
    assert (one["best_frame_index"], one["best_stamp_ns"]) == (2, 1_200_000_000)
    assert (one["best_x"], one["best_y"], one["best_w"], one["best_h"]) == (20.0, 20.0, 30.0, 40.0)
    assert one["row_x"] == pytest.approx(102.0)  # median of 100, 102, 103
    assert out[3]["frames_seen"] == 1


def test_best_box_tie_goes_to_the_earliest() -> None:
    rows = [box(1, 5, 0.9), box(1, 2, 0.9), box(1, 7, 0.4)]
    (one,) = build_bunches(table(rows), recording="rec").to_pylist()
    assert one["best_frame_index"] == 2


def test_a_frame_twice_is_seen_once() -> None:
    rows = [box(1, 0, 0.9), box(1, 0, 0.8), box(1, 1, 0.7)]
    (one,) = build_bunches(table(rows), recording="rec").to_pylist()
    assert one["frames_seen"] == 2


@pytest.mark.parametrize(
    ("depths", "expected"),
    [
        pytest.param([0.8, 0.9, 1.0, None], 0.9, id="odd-count-median-skipping-null"),
        pytest.param([0.8, 1.0, None, None], 0.9, id="even-count-mean-of-middle"),
        pytest.param([0.8, float("nan"), 1.2, None], 1.0, id="nan-is-missing"),
        pytest.param([None, None, None, None], None, id="no-depth-is-null-not-zero"),
    ],
)
def test_depth_and_size_medians(depths: list[float | None], expected: float | None) -> None:
    rows = [
        box(1, k, depth_m=d, width_cm=None if d is None else 10 * d, height_cm=None if d is None else 20 * d)
        for k, d in enumerate(depths)
    ]
    rows.append(box(1, 9, state="coasting", depth_m=5.0, width_cm=50.0, height_cm=100.0))  # not counted
    (one,) = build_bunches(table(rows), recording="rec").to_pylist()
    if expected is None:
        assert one["distance_m"] is None and one["width_cm"] is None and one["height_cm"] is None
    else:
        assert one["distance_m"] == pytest.approx(expected, rel=1e-6)
        assert one["width_cm"] == pytest.approx(10 * expected, rel=1e-6)
        assert one["height_cm"] == pytest.approx(20 * expected, rel=1e-6)


def test_tracks_without_the_per_box_columns(tmp_path: Path) -> None:
    """A tracks.parquet written before the per-box columns still counts."""
    path = tmp_path / "tracks.parquet"
    pq.write_table(table([box(1, 0), box(1, 1, 0.95), box(2, 3)], BARE_SCHEMA), path)
    out = build_bunches(pq.read_table(path), recording="rec")
    assert out.num_rows == 2
    for r in out.to_pylist():
        assert r["row_id"] is None and r["rows_spanned"] == [] and r["spans_rows"] is False
        assert r["latitude"] is None and r["longitude"] is None
        assert r["distance_m"] is None and r["width_cm"] is None and r["height_cm"] is None
        assert r["merged_from"] == [] and r["side"] == CAM


def test_row_is_where_best_seen_and_spans_are_listed() -> None:
    rows = [
        box(1, 0, 0.5, row_id="4"),
        box(1, 1, 0.9, row_id="5"),
        box(1, 2, 0.6, row_id="4"),
        box(2, 3, 0.9, row_id=None),  # best box with no row: the next best one's row
        box(2, 4, 0.7, row_id="5"),
        box(2, 5, 0.4, row_id="6"),
        box(3, 6, 0.8),
    ]
    out = by_track(build_bunches(table(rows), recording="rec"))
    assert (out[1]["row_id"], out[1]["rows_spanned"], out[1]["spans_rows"]) == ("5", ["4", "5"], True)
    assert (out[2]["row_id"], out[2]["rows_spanned"], out[2]["spans_rows"]) == ("5", ["5", "6"], True)
    assert (out[3]["row_id"], out[3]["rows_spanned"], out[3]["spans_rows"]) == (None, [], False)


def test_cameras_are_separate_bunches_and_side_names() -> None:
    rows = [box(1, 0), box(1, 1, image_topic="/left/image"), box(1, 2, image_topic="/left/image")]
    out = build_bunches(table(rows), recording="rec")
    assert out.column("image_topic").to_pylist() == [CAM, "/left/image"]  # sorted by topic
    assert out.column("side").to_pylist() == out.column("image_topic").to_pylist()
    assert out.column("frames_seen").to_pylist() == [1, 2]
    named = build_bunches(table(rows), recording="rec", side="left")
    assert named.column("side").to_pylist() == ["left", "left"]


def test_rows_are_sorted_by_first_sighting() -> None:
    rows = [box(7, 1), box(3, 5), box(9, 0), box(5, 1)]
    out = build_bunches(table(rows), recording="rec")
    assert out.column("track_id").to_pylist() == [9, 5, 7, 3]


def test_merged_from() -> None:
    rows = [box(1, 0), box(4, 2)]
    out = by_track(build_bunches(table(rows), recording="rec", merged_from={1: [12, 1, 7]}))
    assert out[1]["merged_from"] == [1, 7, 12]
    assert out[4]["merged_from"] == []


def test_no_matched_box_gives_an_empty_table() -> None:
    out = build_bunches(table([box(1, 0, state="coasting")]), recording="rec")
    assert out.num_rows == 0 and out.schema == BUNCHES_SCHEMA


# --- a row map near 46.0 N 11.1 E: rows A and B, 40 m long, running north, 2.5 m apart ---

GEOD = Geod(ellps="WGS84")
LAT0, LON0 = 46.0, 11.1


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    lon1, lat1, _ = GEOD.fwd(lon, lat, 0.0, north_m)
    lon2, lat2, _ = GEOD.fwd(lon1, lat1, 90.0, east_m)
    return lat2, lon2


def write_row_map(path: Path) -> Path:
    feats = []
    for row_id, east in (("A", 0.0), ("B", 2.5)):
        a = offset(LAT0, LON0, 0.0, east)
        b = offset(LAT0, LON0, 40.0, east)
        feats.append(
            {
                "type": "Feature",
                "properties": {"row_id": row_id},
                "geometry": {"type": "LineString", "coordinates": [[a[1], a[0]], [b[1], b[0]]]},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}), encoding="utf-8")
    return path


def test_row_map_places_boxes_by_position(tmp_path: Path) -> None:
    row_map = RowMap.from_geojson(write_row_map(tmp_path / "rows.geojson"))
    on_a = offset(LAT0, LON0, 10.0, -0.5)  # 0.5 m west of A
    on_b = offset(LAT0, LON0, 20.0, 2.9)  # 0.4 m east of B
    headland = offset(LAT0, LON0, 55.0, 0.0)  # 15 m past the rows' end
    rows = [
        box(1, 0, 0.5, latitude=on_a[0], longitude=on_a[1], row_id="X"),  # the map wins over row_id
        box(1, 1, 0.9, latitude=on_b[0], longitude=on_b[1]),
        box(2, 2, 0.9, latitude=headland[0], longitude=headland[1], row_id="B"),
        box(2, 3, 0.3, latitude=on_a[0], longitude=on_a[1]),
        box(3, 4, 0.9, row_id="B"),  # no position: its row_id stands
    ]
    out = by_track(build_bunches(table(rows), recording="rec", row_map=row_map, gnss_tolerance_m=1.0))
    assert (out[1]["row_id"], out[1]["rows_spanned"]) == ("B", ["A", "B"])
    assert out[1]["latitude"] == pytest.approx(on_b[0]) and out[1]["longitude"] == pytest.approx(on_b[1])
    # best box on the headland: unassigned there, so the row of its next best box
    assert (out[2]["row_id"], out[2]["rows_spanned"]) == ("A", ["A"])
    assert out[2]["latitude"] == pytest.approx(headland[0])
    assert (out[3]["row_id"], out[3]["latitude"]) == ("B", None)
    tight = by_track(build_bunches(table(rows), recording="rec", row_map=row_map, gnss_tolerance_m=0.1))
    assert (tight[1]["row_id"], tight[1]["rows_spanned"]) == (None, [])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        pytest.param(lambda t: t.drop_columns(["state", "score"]), "score, state", id="missing-columns"),
        pytest.param(
            lambda t: t.set_column(t.schema.get_field_index("score"), "score", pa.array(["high"])),
            "column score holds string",
            id="wrong-type",
        ),
        pytest.param(
            lambda t: t.set_column(
                t.schema.get_field_index("track_id"), "track_id", pa.array([None], type=pa.int64())
            ),
            "track_id",
            id="null-ids",
        ),
    ],
)
def test_bad_tracks_tables(change: Any, message: str) -> None:
    with pytest.raises(TracksTableError, match=message):
        build_bunches(change(table([box(1, 0)])), recording="rec")


def test_conform_and_read_bunches(tmp_path: Path) -> None:
    out = build_bunches(table([box(1, 0), box(2, 1)]), recording="rec")
    extra = out.append_column("note", pa.array(["a", "b"]))
    assert conform_bunches(extra).schema == BUNCHES_SCHEMA
    with pytest.raises(BunchesTableError, match=r"lacks column.*side"):
        conform_bunches(out.drop_columns(["side"]))
    path = tmp_path / "bunches.parquet"
    pq.write_table(out, path)
    assert read_bunches(path).equals(out)
    with pytest.raises(BunchesFileError, match="no such file"):
        read_bunches(tmp_path / "none.parquet")
    (tmp_path / "junk.parquet").write_text("not parquet", encoding="utf-8")
    with pytest.raises(BunchesFileError, match=r"junk\.parquet: cannot read as Parquet"):
        read_bunches(tmp_path / "junk.parquet")
    pq.write_table(out.drop_columns(["row_id"]), tmp_path / "old.parquet")
    with pytest.raises(BunchesFileError, match=r"old\.parquet: not a bunches table.*row_id"):
        read_bunches(tmp_path / "old.parquet")


def test_many_boxes_match_a_plain_loop() -> None:
    """The vectorised grouping against a per-track loop, on a few thousand random boxes."""
    rng = np.random.default_rng(3)
    rows = [
        box(
            int(rng.integers(0, 60)),
            int(f),
            float(rng.uniform(0.1, 1.0)),
            state="matched" if rng.random() < 0.8 else "coasting",
            image_topic=["/a", "/b"][int(rng.integers(0, 2))],
            depth_m=None if rng.random() < 0.3 else float(rng.uniform(0.5, 2.0)),
        )
        for f in rng.permutation(3000)
    ]
    out = build_bunches(table(rows), recording="rec").to_pylist()
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        if r["state"] == "matched":
            groups.setdefault((r["image_topic"], r["track_id"]), []).append(r)
    assert len(out) == len(groups)
    for b in out:
        mine = groups[(b["image_topic"], b["track_id"])]
        best = max(mine, key=lambda r: (np.float32(r["score"]), -r["stamp_ns"]))
        assert b["best_frame_index"] == best["frame_index"]
        assert b["frames_seen"] == len(mine)
        assert b["first_stamp_ns"] == min(r["stamp_ns"] for r in mine)
        depths = [np.float32(r["depth_m"]) for r in mine if r["depth_m"] is not None]
        if depths:
            assert b["distance_m"] == pytest.approx(float(np.median(depths)), rel=1e-6)
        else:
            assert b["distance_m"] is None


@pytest.mark.parametrize("schema", [TRACKS_SCHEMA, BARE_SCHEMA], ids=["as-process-writes", "before-sizes"])
def test_counted_boxes_are_the_matched_rows_in_order_and_count_the_same(
    schema: pa.Schema, tmp_path: Path
) -> None:
    from agrisort_logs.count import RowTimeline, count_walk, counted_boxes

    rng = np.random.default_rng(3)
    rows = []
    for frame in range(120):
        for tid in (1 + frame // 30, 7 + frame // 40):
            state = "matched" if rng.random() < 0.6 else "coasting"
            rows.append(box(tid, frame, score=float(rng.uniform(0.3, 0.9)), state=state))
    path = tmp_path / "tracks.parquet"
    pq.write_table(table(rows, schema), path, row_group_size=17)  # many row groups
    read = counted_boxes(path)
    whole = pq.read_table(path)
    assert read.column_names == [c for c in schema.names if c not in ("recording", "class_id")]
    assert set(read.column("state").to_pylist()) == {"matched"}
    expected = whole.filter(pa.compute.equal(whole.column("state"), "matched")).select(read.column_names)
    for name in ("image_topic", "state"):  # kept dictionary-encoded: 4 bytes a box
        assert pa.types.is_dictionary(read.schema.field(name).type)
    assert read.cast(expected.schema).equals(expected)
    timeline = RowTimeline([0, 1_000_000_000 + 60 * 100_000_000], ["row-1", "row-2"])  # a change mid-walk
    counted = count_walk(read, recording="rec", timeline=timeline)
    assert counted.bunches.equals(count_walk(whole, recording="rec", timeline=timeline).bunches)
    assert counted.bunches.num_rows == len({r["track_id"] for r in rows if r["state"] == "matched"})


def test_the_boxes_gathered_as_the_table_is_written_are_those_read_back(tmp_path: Path) -> None:
    from agrisort_logs.count import CountedBoxes, counted_boxes
    from agrisort_logs.write.tables import TableWriter

    rng = np.random.default_rng(5)
    rows = []
    for frame in range(90):
        for tid in (1 + frame // 25, 9):
            state = "matched" if rng.random() < 0.5 else "coasting"
            rows.append(box(tid, frame, score=float(rng.uniform(0.3, 0.9)), state=state))
    rows[4]["row_x"] = float("nan")  # made null on the way to the file: the gathered rows too
    rows[7]["depth_m"] = float("inf")
    writer = TableWriter(tmp_path / "tracks.parquet", TRACKS_SCHEMA, rows_per_group=13)
    gathered = CountedBoxes(TRACKS_SCHEMA)
    writer.keep = gathered.add
    t = table(rows, TRACKS_SCHEMA)
    for start in range(0, len(rows), 10):
        part = t.slice(start, 10).to_pydict()
        writer.append(**part)
    writer.commit()
    read = counted_boxes(tmp_path / "tracks.parquet")
    assert read.num_rows == sum(r["state"] == "matched" for r in rows) > 0
    assert gathered.table().equals(read)
    assert CountedBoxes(TRACKS_SCHEMA).table().num_rows == 0
