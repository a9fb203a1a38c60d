"""yield_table: bunches added up per row, over recordings and cameras; written and rendered."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from pyproj import Geod

import agrisort_logs
from agrisort_logs.count.bunches import BUNCHES_SCHEMA
from agrisort_logs.count.errors import BunchesTableError
from agrisort_logs.count.rowmap import RowMap
from agrisort_logs.count.yields import (
    METADATA_SETTINGS,
    METADATA_VERSION,
    YIELD_SCHEMA,
    row_sort_key,
    write_table,
    yield_json,
    yield_markdown,
    yield_records,
    yield_table,
)
from agrisort_logs.errors import OutputError

GEOD = Geod(ellps="WGS84")
LAT0, LON0 = 46.0, 11.1


def bunch(
    recording: str = "rec",
    row_id: str | None = "1",
    track_id: int = 1,
    side: str = "/cam",
    width: float | None = None,
    height: float | None = None,
    distance: float | None = None,
) -> dict[str, Any]:
    return {
        "recording": recording,
        "image_topic": side,
        "row_id": row_id,
        "rows_spanned": [] if row_id is None else [row_id],
        "spans_rows": False,
        "track_id": track_id,
        "first_stamp_ns": track_id,
        "last_stamp_ns": track_id + 1,
        "frames_seen": 3,
        "mean_score": 0.8,
        "best_frame_index": 0,
        "best_stamp_ns": track_id,
        "best_x": 1.0,
        "best_y": 2.0,
        "best_w": 3.0,
        "best_h": 4.0,
        "row_x": 5.0,
        "row_y": 6.0,
        "latitude": None,
        "longitude": None,
        "distance_m": distance,
        "width_cm": width,
        "height_cm": height,
        "merged_from": [],
        "side": side,
    }


def bunches(rows: list[dict[str, Any]]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=BUNCHES_SCHEMA)


def walk(recording: str, counts: dict[str | None, int], side: str = "/cam") -> pa.Table:
    rows, k = [], 0
    for row_id, n in counts.items():
        for _ in range(n):
            k += 1
            rows.append(bunch(recording, row_id, k, side, width=5.0 + k, height=8.0, distance=0.9))
    return bunches(rows)


def by_row(table: pa.Table) -> dict[str | None, dict[str, Any]]:
    return {r["row_id"]: r for r in table.to_pylist()}


def test_schema_is_pinned() -> None:
    expected = [
        ("row_id", pa.string()),
        ("bunches", pa.int64()),
        ("bunches_per_m", pa.float64()),
        ("row_length_m", pa.float64()),
        ("median_width_cm", pa.float32()),
        ("median_height_cm", pa.float32()),
        ("median_distance_m", pa.float32()),
        ("recordings", pa.list_(pa.string())),
        ("sides", pa.list_(pa.string())),
        ("sides_merged", pa.bool_()),
        ("unassigned", pa.bool_()),
    ]
    assert [(f.name, f.type) for f in YIELD_SCHEMA] == expected
    assert yield_table(walk("a", {"1": 1})).schema == YIELD_SCHEMA


def test_rows_in_natural_order_then_the_unassigned_row() -> None:
    out = yield_table(walk("a", {"10": 2, None: 3, "2": 1, "row9": 1, "row10": 4}))
    assert out.column("row_id").to_pylist() == ["2", "10", "row9", "row10", None]
    assert out.column("bunches").to_pylist() == [1, 2, 1, 4, 3]
    assert out.column("unassigned").to_pylist() == [False, False, False, False, True]


def test_no_unassigned_row_when_every_bunch_has_a_row() -> None:
    out = yield_table(walk("a", {"1": 2}))
    assert out.column("unassigned").to_pylist() == [False]


def test_empty_input() -> None:
    assert yield_table([]).num_rows == 0
    assert yield_table(bunches([])).schema == YIELD_SCHEMA


def test_two_recordings_add_up() -> None:
    a = walk("walk-a", {"1": 3, "2": 1, None: 1})
    b = walk("walk-b", {"2": 4, "3": 2, None: 2})
    merged = by_row(yield_table([a, b]))
    one, two = by_row(yield_table(a)), by_row(yield_table(b))
    for row in ("1", "2", "3", None):
        expected = one.get(row, {}).get("bunches", 0) + two.get(row, {}).get("bunches", 0)
        assert merged[row]["bunches"] == expected
    assert merged["2"]["recordings"] == ["walk-a", "walk-b"]
    assert merged["1"]["recordings"] == ["walk-a"]
    assert sum(r["bunches"] for r in merged.values()) == a.num_rows + b.num_rows


def test_medians_over_all_bunches_and_nulls_without_depth() -> None:
    rows = [
        bunch("a", "1", 1, width=4.0, height=6.0, distance=0.8),
        bunch("a", "1", 2, width=None, height=None, distance=None),
        bunch("b", "1", 1, width=8.0, height=10.0, distance=1.0),
        bunch("b", "1", 2, width=6.0, height=8.0, distance=1.2),
        bunch("b", "2", 3),  # no depth at all
    ]
    out = by_row(yield_table(bunches(rows)))
    assert out["1"]["median_width_cm"] == pytest.approx(6.0)
    assert out["1"]["median_height_cm"] == pytest.approx(8.0)
    assert out["1"]["median_distance_m"] == pytest.approx(1.0)
    assert out["2"]["median_width_cm"] is None
    assert out["2"]["median_height_cm"] is None
    assert out["2"]["median_distance_m"] is None


@pytest.mark.parametrize(
    ("sides", "merged"),
    [pytest.param(["/left"], True, id="one-side"), pytest.param(["/left", "/right"], False, id="two-sides")],
)
def test_sides(sides: list[str], merged: bool) -> None:
    tables = [walk("a", {"1": 2}, side=s) for s in sides]
    (row,) = yield_table(tables).to_pylist()
    assert row["sides"] == sides
    assert row["sides_merged"] is merged
    assert row["bunches"] == 2 * len(sides)


def test_a_camera_given_twice_is_refused() -> None:
    a = walk("walk-a", {"1": 2})
    with pytest.raises(BunchesTableError, match="walk-a is in bunches tables 1 and 2"):
        yield_table([a, a])


def test_not_a_bunches_table() -> None:
    with pytest.raises(BunchesTableError, match="lacks column"):
        yield_table(pa.table({"row_id": ["1"]}))


def row_map(tmp_path: Path) -> tuple[RowMap, dict[str, float]]:
    feats, lengths = [], {}
    for row_id, east, north in (("1", 0.0, 40.0), ("2", 2.5, 25.0)):
        lon_a, lat_a, _ = GEOD.fwd(LON0, LAT0, 90.0, east)
        lon_b, lat_b, _ = GEOD.fwd(lon_a, lat_a, 0.0, north)
        lengths[row_id] = GEOD.inv(lon_a, lat_a, lon_b, lat_b)[2]
        geom = {"type": "LineString", "coordinates": [[lon_a, lat_a], [lon_b, lat_b]]}
        feats.append({"type": "Feature", "properties": {"row_id": row_id}, "geometry": geom})
    path = tmp_path / "rows.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}), encoding="utf-8")
    return RowMap.from_geojson(path), lengths


def test_row_lengths_and_bunches_per_metre(tmp_path: Path) -> None:
    rmap, lengths = row_map(tmp_path)
    out = by_row(yield_table(walk("a", {"1": 8, "2": 5, "7": 1, None: 2}), rmap))
    for row in ("1", "2"):
        assert out[row]["row_length_m"] == pytest.approx(lengths[row], rel=0.005)
        assert out[row]["bunches_per_m"] == pytest.approx(out[row]["bunches"] / lengths[row], rel=0.005)
    assert out["7"]["row_length_m"] is None and out["7"]["bunches_per_m"] is None  # not in the map
    assert out[None]["row_length_m"] is None and out[None]["bunches_per_m"] is None
    plain = by_row(yield_table(walk("a", {"1": 8})))
    assert plain["1"]["row_length_m"] is None and plain["1"]["bunches_per_m"] is None


def test_write_table_is_whole_and_carries_version_and_settings(tmp_path: Path) -> None:
    out = yield_table(walk("a", {"1": 2, None: 1}))
    path = tmp_path / "new" / "yield.parquet"
    write_table(out, path, {"inputs": [tmp_path / "a"], "tolerance_m": 3.0})
    assert sorted(p.name for p in path.parent.iterdir()) == ["yield.parquet"]  # no temporary left
    back = pq.read_table(path)
    assert back.select(YIELD_SCHEMA.names).cast(YIELD_SCHEMA).equals(out)
    meta = back.schema.metadata
    assert meta[METADATA_VERSION.encode()].decode() == agrisort_logs.__version__
    assert json.loads(meta[METADATA_SETTINGS.encode()]) == {
        "inputs": [str(tmp_path / "a")],
        "tolerance_m": 3.0,
    }


def test_write_table_failure_is_an_output_error(tmp_path: Path) -> None:
    target = tmp_path / "yield.parquet"
    (target / "inside").mkdir(parents=True)  # a folder where the file must go
    with pytest.raises(OutputError, match=r"yield\.parquet: cannot write"):
        write_table(yield_table(walk("a", {"1": 1})), target, {})
    assert (target / "inside").is_dir()
    assert [p.name for p in tmp_path.iterdir()] == ["yield.parquet"]  # the temporary file is gone


def test_markdown_and_json() -> None:
    out = yield_table([walk("a", {"2": 2, None: 1}, side="/left"), walk("a", {"2": 1}, side="/right")])
    text = yield_markdown(out)
    lines = text.splitlines()
    assert lines[0].startswith("| row | bunches | bunches/m |")
    assert lines[2].startswith("| 2 | 3 | - | - | ")
    assert lines[3].startswith("| (unassigned) | 1 |")
    assert lines[4].startswith("| total | 4 |")
    assert "row(s) 2 were seen by several cameras" in text
    payload = json.loads(yield_json(out))
    assert payload["bunches"] == 4 and payload["unassigned"] == 1
    assert [r["row_id"] for r in payload["rows"]] == ["2", None]
    assert payload["rows"][0]["median_width_cm"] == 6.0
    assert payload["rows"][0]["median_distance_m"] == 0.9  # float32 0.9 written as 0.9, not 0.8999999761
    assert yield_records(out)[0]["sides"] == ["/left", "/right"]


def test_row_sort_key() -> None:
    ids = ["B10", "b2", "10", "2", "B2", "A"]
    assert sorted(ids, key=row_sort_key) == ["2", "10", "A", "B2", "B10", "b2"]
