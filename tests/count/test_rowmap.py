from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from pyproj import Geod

from agrisort_logs.count.errors import RowMapError
from agrisort_logs.count.rowmap import GnssTrack, RowMap
from agrisort_logs.errors import AgrisortLogsError

GEOD = Geod(ellps="WGS84")
LAT0, LON0 = 46.0, 11.1  # a vineyard near Trento
BEARING = 30.0  # the rows run NNE
SPACING = 2.5  # metres between rows
LENGTH = 40.0  # metres
S = 1_000_000_000


def move(lon: float, lat: float, azimuth: float, dist: float) -> tuple[float, float]:
    lo, la, _ = GEOD.fwd(lon, lat, azimuth, dist)
    return float(lo), float(la)


def row_start(k: int) -> tuple[float, float]:
    """The first point of row k: rows side by side, SPACING apart, to the right of the first."""
    return move(LON0, LAT0, BEARING + 90, k * SPACING)


def row_coords(k: int, length: float = LENGTH) -> list[list[float]]:
    lon, lat = row_start(k)
    mid = move(lon, lat, BEARING, length / 2)  # a middle vertex: lines are not just two points
    end = move(lon, lat, BEARING, length)
    return [[lon, lat, 210.0], list(mid), list(end)]


def feature(row_id: Any, geometry: dict[str, Any] | None) -> dict[str, Any]:
    return {"type": "Feature", "properties": {"row_id": row_id, "variety": "Teroldego"}, "geometry": geometry}


def line(coords: list[list[Any]]) -> dict[str, Any]:
    return {"type": "LineString", "coordinates": coords}


def write_map(tmp_path: Path, features: list[dict[str, Any]], **extra: Any) -> Path:
    path = tmp_path / "rows.geojson"
    path.write_text(
        json.dumps({"type": "FeatureCollection", "features": features, **extra}), encoding="utf-8"
    )
    return path


@pytest.fixture
def vineyard(tmp_path: Path) -> RowMap:
    # row "A1"; row 2 (a number); row "3" (a float); row "R4" in two pieces with a 6 m gap for a pylon
    lon4, lat4 = row_start(3)
    piece1 = [[lon4, lat4], list(move(lon4, lat4, BEARING, 15))]
    piece2 = [list(move(lon4, lat4, BEARING, 21)), list(move(lon4, lat4, BEARING, LENGTH))]
    features = [
        feature("A1", line(row_coords(0))),
        feature(2, line(row_coords(1))),
        feature(3.0, line(row_coords(2))),
        feature("R4", {"type": "MultiLineString", "coordinates": [piece1, piece2]}),
    ]
    return RowMap.from_geojson(write_map(tmp_path, features))


def offset_point(k: int, along: float, side: float) -> tuple[float, float]:
    """(lat, lon) ``along`` metres down row k and ``side`` metres to its right."""
    lon, lat = move(*row_start(k), BEARING, along)
    lon, lat = move(lon, lat, BEARING + 90, side)
    return lat, lon


def test_ids_and_lengths_match_geodesics(vineyard: RowMap) -> None:
    assert vineyard.row_ids == ["A1", "2", "3", "R4"]
    assert len(vineyard) == 4 and "2" in vineyard and 2 not in vineyard
    for k, rid in enumerate(["A1", "2", "3"]):
        c = np.array([p[:2] for p in row_coords(k)])
        geodesic = GEOD.line_length(c[:, 0], c[:, 1])
        assert vineyard.length_m(rid) == pytest.approx(geodesic, rel=0.005)
        assert vineyard.length_m(rid) == pytest.approx(LENGTH, abs=0.001)  # far inside 0.5%
    assert vineyard.length_m("R4") == pytest.approx(LENGTH - 6, abs=0.001)
    with pytest.raises(KeyError, match="no row '5'"):
        vineyard.length_m("5")


@pytest.mark.parametrize(
    ("k", "along", "side", "row", "distance", "along_m"),
    [
        pytest.param(0, 20, -1.0, "A1", 1.0, 20.0, id="1m-left-of-first-row"),
        pytest.param(1, 5, 1.0, "2", 1.0, 5.0, id="1m-right-of-row-2"),
        pytest.param(2, 33, 0.0, "3", 0.0, 33.0, id="on-row-3"),
        pytest.param(1, 10, 1.2, "2", 1.2, 10.0, id="nearer-row-2-than-row-3"),
        pytest.param(1, 10, 1.3, "3", 1.2, 10.0, id="nearer-row-3-than-row-2"),
        pytest.param(3, 30, 0.5, "R4", 0.5, 30.0 - 6.0, id="second-piece-along-skips-the-gap"),
        pytest.param(3, 17, 0.0, "R4", 2.0, 15.0, id="in-the-gap-nearest-end-of-first-piece"),
        pytest.param(0, -1.0, 0.0, "A1", 1.0, 0.0, id="just-before-row-start"),
        pytest.param(0, -5.0, 0.0, None, 5.0, math.nan, id="headland-before"),
        pytest.param(2, LENGTH + 8, 0.0, None, 8.0, math.nan, id="headland-after"),
        pytest.param(3, 30, 4.0, None, 4.0, math.nan, id="beyond-last-row"),
    ],
)
def test_assign(
    vineyard: RowMap, k: int, along: float, side: float, row: str | None, distance: float, along_m: float
) -> None:
    lat, lon = offset_point(k, along, side)
    rows, dist, pos = vineyard.assign([lat], [lon], tolerance_m=3.0)
    assert rows == [row]
    assert dist[0] == pytest.approx(distance, abs=0.01)
    assert pos[0] == pytest.approx(along_m, abs=0.01, nan_ok=True)


def test_assign_vectorised_agrees_with_shapely_and_handles_nan(vineyard: RowMap) -> None:
    rng = np.random.default_rng(4)
    pts = [offset_point(int(rng.integers(4)), rng.uniform(-10, 50), rng.uniform(-6, 6)) for _ in range(300)]
    lat = np.array([p[0] for p in pts] + [np.nan, LAT0])
    lon = np.array([p[1] for p in pts] + [LON0, np.nan])
    rows, dist, along = vineyard.assign(lat, lon, tolerance_m=1.0)
    assert rows[-2:] == [None, None] and np.isnan(dist[-2:]).all() and np.isnan(along[-2:]).all()
    x, y = vineyard.to_local(lat[:-2], lon[:-2])
    geoms = [vineyard.geometry(r) for r in vineyard.row_ids]
    for i, (px, py) in enumerate(zip(x, y, strict=True)):
        d = [float(shapely.distance(g, shapely.Point(px, py))) for g in geoms]
        assert dist[i] == pytest.approx(min(d), abs=1e-9)
        want = vineyard.row_ids[int(np.argmin(d))] if min(d) <= 1.0 else None
        assert rows[i] == want
        assert np.isnan(along[i]) == (want is None)
    assigned = sum(r is not None for r in rows)
    assert 0 < assigned < 300  # the draw has both


def test_assign_tolerance(vineyard: RowMap) -> None:
    lat, lon = offset_point(0, 20, -1.0)
    assert vineyard.assign([lat], [lon], 0.99)[0] == [None]
    assert vineyard.assign([lat], [lon], 1.01)[0] == ["A1"]
    assert vineyard.assign([], [], 1.0)[0] == []
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="tolerance"):
            vineyard.assign([lat], [lon], bad)


def test_to_local_is_metric(vineyard: RowMap) -> None:
    lat_c, lon_c = vineyard.centre
    lon_e, lat_e = move(lon_c, lat_c, 90, 10.0)
    lon_n, lat_n = move(lon_c, lat_c, 0, 25.0)
    x, y = vineyard.to_local([lat_c, lat_e, lat_n, np.nan], [lon_c, lon_e, lon_n, np.nan])
    np.testing.assert_allclose(x[:3], [0, 10, 0], atol=1e-6)
    np.testing.assert_allclose(y[:3], [0, 0, 25], atol=1e-6)
    assert np.isnan(x[3]) and np.isnan(y[3])
    # the centre is the middle of the rows' bounding box
    allc = np.array([c for k in range(4) for c in (row_start(k), move(*row_start(k), BEARING, LENGTH))])
    assert lon_c == pytest.approx((allc[:, 0].min() + allc[:, 0].max()) / 2)
    assert lat_c == pytest.approx((allc[:, 1].min() + allc[:, 1].max()) / 2)


UTM_COORDS = [[664_000.0, 5_096_000.0], [664_000.0, 5_096_040.0]]


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        pytest.param(
            {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"name": "x"}}]},
            r"feature 0: no row_id property \(text or number; properties: name\)",
            id="missing-row-id",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature(True, line(row_coords(0)))]},
            "feature 0: no row_id",
            id="bool-row-id",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature(" ", line(row_coords(0)))]},
            "feature 0: empty row_id",
            id="blank-row-id",
        ),
        pytest.param(
            {
                "type": "FeatureCollection",
                "features": [feature(7, line(row_coords(0))), feature("7", line(row_coords(1)))],
            },
            r"feature 1: row_id '7' is also feature 0's",
            id="duplicate-id",
        ),
        pytest.param(
            {
                "type": "FeatureCollection",
                "features": [feature("A", {"type": "Point", "coordinates": [LON0, LAT0]})],
            },
            r"feature 0 \(row A\): geometry is Point, not a LineString or MultiLineString",
            id="point",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", None)]},
            "geometry is missing",
            id="no-geometry",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", line([[LON0, LAT0]]))]},
            "at least two positions",
            id="one-point",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", line([[LON0, LAT0], [LON0, LAT0]]))]},
            "row A: the line has zero length",
            id="zero-length",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", line([[LON0, LAT0], ["11.2", LAT0]]))]},
            r"a position is \['11.2', 46.0\], not \[lon, lat\]",
            id="text-coordinate",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", line(UTM_COORDS))]},
            r"coordinates such as \(664000, 5.096e\+06\) are not lon/lat.*EPSG:4326",
            id="projected-utm",
        ),
        pytest.param(
            {"type": "FeatureCollection", "features": [feature("A", line([[0.0, 0.0], [0.0, 40.0]]))]},
            "the rows span 40 degrees.*are the coordinates lon/lat",
            id="local-metres",
        ),
        pytest.param(
            {
                "type": "FeatureCollection",
                "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32632"}},
                "features": [feature("A", line(row_coords(0)))],
            },
            "the map's 'crs' is urn:ogc:def:crs:EPSG::32632, not WGS 84",
            id="crs-member-utm",
        ),
        pytest.param({"type": "FeatureCollection", "features": []}, "no rows", id="no-features"),
        pytest.param({"type": "FeatureCollection"}, "no 'features' list", id="no-features-member"),
        pytest.param(
            feature("A", line(row_coords(0))),
            "a Feature instead of a GeoJSON FeatureCollection",
            id="feature",
        ),
        pytest.param([1, 2], "a list instead of a GeoJSON FeatureCollection", id="list"),
    ],
)
def test_from_geojson_errors(tmp_path: Path, doc: Any, match: str) -> None:
    path = tmp_path / "rows.geojson"
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(RowMapError, match=match) as info:
        RowMap.from_geojson(path)
    assert str(info.value).startswith(f"{path}: ")
    assert "\n" not in str(info.value)
    assert isinstance(info.value, AgrisortLogsError)


def test_from_geojson_crs84_member_is_fine(tmp_path: Path) -> None:
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}
    path = write_map(tmp_path, [feature("A", line(row_coords(0)))], crs=crs)
    assert RowMap.from_geojson(path).row_ids == ["A"]


def test_from_geojson_unreadable(tmp_path: Path) -> None:
    with pytest.raises(RowMapError, match="cannot read the row map"):
        RowMap.from_geojson(tmp_path / "missing.geojson")
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "FeatureCollection",\n "features": [}', encoding="utf-8")
    with pytest.raises(RowMapError, match=r"not JSON .* at line 2 column"):
        RowMap.from_geojson(bad)


@pytest.mark.parametrize(
    "text",
    [
        '{"type": "FeatureCollection", "features": [' + "[" * 200_000 + "]" * 200_000 + "]}",
        '{"type": "FeatureCollection", "features": [], "n": ' + "9" * 5000 + "}",
    ],
    ids=["nested-200000-deep", "5000-digit-integer"],
)
def test_from_geojson_json_it_cannot_hold(tmp_path: Path, text: str) -> None:
    path = tmp_path / "rows.geojson"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RowMapError, match="not a row map this tool can read") as info:
        RowMap.from_geojson(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_a_self_crossing_row_line_is_refused(tmp_path: Path) -> None:
    lon, lat = row_start(0)
    a, b = move(lon, lat, BEARING, 2.0), move(lon, lat, BEARING + 90, 1.0)
    c = move(b[0], b[1], BEARING, 2.0)
    crossing = [[lon, lat], list(c), list(b), list(a)]  # a bow tie: its second leg crosses its fourth
    path = write_map(tmp_path, [feature("A", line(crossing))])
    with pytest.raises(RowMapError, match="row A: the line crosses or goes back over itself"):
        RowMap.from_geojson(path)
    back = [[lon, lat], list(a), [lon, lat], list(a)]  # walked back and forth: 3 times its length
    path = write_map(tmp_path, [feature("B", line(back))])
    with pytest.raises(RowMapError, match="row B: the line crosses or goes back over itself"):
        RowMap.from_geojson(path)


# --- GNSS -------------------------------------------------------------------------------------------


def test_gnss_interpolates_and_gives_nan_across_long_gaps() -> None:
    # fixes at 0, 1 s, 2 s, then a 5 s outage, then 7 s and 8 s
    stamps = np.array([0, 1, 2, 7, 8]) * S
    lat = np.array([46.0, 46.001, 46.002, 46.007, 46.008])
    lon = np.array([11.1, 11.102, 11.104, 11.114, 11.116])
    track = GnssTrack(stamps, lat, lon)
    q = np.array([-1.1, -0.9, 0, 0.25, 1, 1.5, 2, 2.1, 4.5, 6.9, 7, 7.5, 8, 8.9, 9.1]) * S
    got_lat, got_lon = track.at(q.astype(np.int64))
    want_lat = [np.nan, 46.0, 46.0, 46.00025, 46.001, 46.0015, 46.002, np.nan, np.nan, np.nan]
    want_lat += [46.007, 46.0075, 46.008, 46.008, np.nan]
    want_lon = [np.nan, 11.1, 11.1, 11.1005, 11.102, 11.103, 11.104, np.nan, np.nan, np.nan]
    want_lon += [11.114, 11.115, 11.116, 11.116, np.nan]
    np.testing.assert_allclose(got_lat, want_lat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_lon, want_lon, rtol=0, atol=1e-12)


def test_gnss_max_gap_setting() -> None:
    track = GnssTrack([0, 5 * S], [46.0, 46.005], [11.1, 11.1], max_gap_ns=6 * S)
    lat, _ = track.at([int(2.5 * S), int(7.9 * S), int(8.1 * S)])
    np.testing.assert_allclose(lat, [46.0025, 46.005, np.nan])
    with pytest.raises(ValueError, match="max_gap_ns"):
        GnssTrack([0], [46.0], [11.1], max_gap_ns=-1)


def test_gnss_drops_no_fix_and_bad_positions_and_sorts() -> None:
    # given out of order; the -1 fix (no fix) and the NaN one are dropped; the duplicate stamp keeps the last
    stamps = [2 * S, 0, S, int(1.5 * S), S, int(0.5 * S)]
    lat = [46.002, 46.0, 0.0, np.nan, 46.001, 46.9]
    lon = [11.1, 11.1, 0.0, 11.1, 11.1, 11.9]
    status = [0, 2, -1, 0, 1, -1]
    track = GnssTrack(stamps, lat, lon, status=status)
    assert len(track) == 3
    assert track.stamps_ns.tolist() == [0, S, 2 * S]
    lat_q, lon_q = track.at([int(0.5 * S), int(1.5 * S)])
    np.testing.assert_allclose(lat_q, [46.0005, 46.0015])
    np.testing.assert_allclose(lon_q, [11.1, 11.1])
    # without a status array every finite fix is kept
    assert len(GnssTrack(stamps, lat, lon)) == 4


def test_gnss_duplicate_stamps_keep_the_last() -> None:
    track = GnssTrack([S, S, 0], [46.5, 46.001, 46.0], [11.1, 11.1, 11.1])
    assert track.lat.tolist() == [46.0, 46.001]


def test_gnss_across_the_antimeridian() -> None:
    track = GnssTrack([0, S], [-16.8, -16.8], [179.9999, -179.9999])
    _, lon = track.at([0, S // 4, S // 2, S])
    np.testing.assert_allclose(
        lon, [179.9999, 179.99995, 180.0 if lon[2] > 0 else -180.0, -179.9999], atol=1e-9
    )


def test_gnss_empty_and_mismatched() -> None:
    lat, lon = GnssTrack([], [], []).at([0, S])
    assert np.isnan(lat).all() and np.isnan(lon).all()
    lat, lon = GnssTrack([0], [46.0], [11.1], status=[-1]).at([0])
    assert np.isnan(lat).all()
    assert GnssTrack([0], [46.0], [11.1]).at([])[0].shape == (0,)
    with pytest.raises(ValueError, match="different lengths"):
        GnssTrack([0, 1], [46.0], [11.1, 11.2])
    with pytest.raises(ValueError, match="different lengths"):
        GnssTrack([0, 1], [46.0, 46.1], [11.1, 11.2], status=[0])


def test_gnss_feeds_assign(vineyard: RowMap) -> None:
    # the robot drives along row 2, 1 m to its right, then out onto the headland
    path = [offset_point(1, d, 1.0) for d in (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)]
    track = GnssTrack(np.arange(6) * S, [p[0] for p in path], [p[1] for p in path])
    lat, lon = track.at(np.array([0.5, 2.5, 4.5]) * S)
    rows, dist, along = vineyard.assign(lat, lon, tolerance_m=1.1)
    assert rows == ["2", "2", None]
    np.testing.assert_allclose(dist[:2], [1.0, 1.0], atol=0.01)
    np.testing.assert_allclose(along[:2], [5.0, 25.0], atol=0.01)
