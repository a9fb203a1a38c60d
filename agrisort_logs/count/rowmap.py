"""A map of the vine rows (lines in lon/lat) and the robot's GNSS track, to place boxes in rows.

:class:`RowMap` reads a GeoJSON FeatureCollection of row lines and keeps them in metres, in an azimuthal
equidistant projection centred on the map (distances within a few km of the centre are true to well
under a millimetre per km). :meth:`RowMap.assign` gives each GNSS position its nearest row within a
tolerance; a position farther than that from every row (on the headland) is unassigned.
:class:`GnssTrack` (:mod:`agrisort_logs.count.gnss`, re-exported here) interpolates the robot's fixes at the
boxes' stamps.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Transformer

from agrisort_logs.count.errors import RowMapError
from agrisort_logs.count.gnss import DEFAULT_MAX_GAP_NS, GnssTrack

__all__ = ["DEFAULT_MAX_GAP_NS", "GnssTrack", "RowMap"]


_MAX_SPAN_DEG = 1.0  # a vineyard's rows span far less; more means the coordinates are not lon/lat
_LONLAT_CRS = ("CRS84", "EPSG::4326", "EPSG:4326", "WGS84", "WGS 84")

Part = Sequence[tuple[float, float]]


class RowMap:
    """The rows of a vineyard as lines, in metres in a local projection.

    Args:
        rows: Each row's line parts, each part a sequence of at least two ``(lon, lat)`` points.
        source: What the rows came from, for messages.

    Raises:
        RowMapError: No rows, a part with fewer than two points, a row of zero length, or coordinates
            that are not lon/lat.
    """

    def __init__(self, rows: Mapping[str, Sequence[Part]], source: str = "row map") -> None:
        self.source = source
        if not rows:
            raise RowMapError(f"{source}: no rows; the row map needs at least one row line")
        coords = [
            np.asarray(part, dtype=np.float64).reshape(-1, 2) for parts in rows.values() for part in parts
        ]
        allc = np.concatenate(coords) if coords else np.empty((0, 2))
        _check_lonlat(source, allc)
        lon0 = float((allc[:, 0].min() + allc[:, 0].max()) / 2)
        lat0 = float((allc[:, 1].min() + allc[:, 1].max()) / 2)
        self.centre = (lat0, lon0)
        """The projection's centre ``(lat, lon)``: the middle of the rows' bounding box."""
        self.crs = CRS.from_proj4(
            f"+proj=aeqd +lat_0={lat0!r} +lon_0={lon0!r} +datum=WGS84 +units=m +no_defs"
        )
        """The local metric CRS the lines are kept in."""
        self._to_local = Transformer.from_crs(CRS.from_epsg(4326), self.crs, always_xy=True)
        self._ids: list[str] = []
        geoms: list[Any] = []
        for row_id, parts in rows.items():
            lines = []
            for part in parts:
                xy = np.asarray(part, dtype=np.float64).reshape(-1, 2)
                if len(xy) < 2:
                    raise RowMapError(f"{source}: row {row_id}: a line needs at least two points")
                x, y = self._to_local.transform(xy[:, 0], xy[:, 1])
                line = shapely.linestrings(np.column_stack([x, y]))
                if not shapely.is_simple(line):
                    raise RowMapError(
                        f"{source}: row {row_id}: the line crosses or goes back over itself; draw the row "
                        "as one line along it, end to end"
                    )
                lines.append(line)
            geom = lines[0] if len(lines) == 1 else shapely.multilinestrings(lines)
            if not float(shapely.length(geom)) > 0:
                raise RowMapError(f"{source}: row {row_id}: the line has zero length; give its two ends")
            self._ids.append(str(row_id))
            geoms.append(geom)
        self._geoms: NDArray[np.object_] = np.array(geoms, dtype=object)
        self._lengths = {
            r: float(v) for r, v in zip(self._ids, shapely.length(self._geoms).tolist(), strict=True)
        }
        self._tree = shapely.STRtree(self._geoms)

    @classmethod
    def from_geojson(cls, path: str | Path) -> RowMap:
        """Read a row map: a GeoJSON FeatureCollection of LineString or MultiLineString features.

        Each feature has a ``row_id`` property (text, or a number, kept as text: ``3`` -> ``"3"``).
        Coordinates are ``[lon, lat]`` in WGS 84 (RFC 7946); a third value (altitude) is ignored.

        Args:
            path: The GeoJSON file.

        Raises:
            RowMapError: The file is missing or not JSON, not a FeatureCollection, or a feature has no
                ``row_id``, a duplicate one, a geometry other than (Multi)LineString, or coordinates that
                are not lon/lat. The message names the file and the feature.
        """
        p = Path(path)
        try:
            doc = json.loads(p.read_text(encoding="utf-8-sig"))
        except OSError as err:
            raise RowMapError(f"{p}: cannot read the row map ({err.strerror}); check the path") from err
        except UnicodeDecodeError as err:
            raise RowMapError(f"{p}: not a UTF-8 text file; give a GeoJSON row map") from err
        except json.JSONDecodeError as err:
            raise RowMapError(
                f"{p}: not JSON ({err.msg} at line {err.lineno} column {err.colno}); give a GeoJSON row map"
            ) from err
        except (RecursionError, ValueError) as err:
            raise RowMapError(
                f"{p}: not a row map this tool can read (JSON nested too deep, or a number of thousands of "
                "digits); give a GeoJSON row map"
            ) from err
        if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
            kind = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
            raise RowMapError(f"{p}: a {kind!s} instead of a GeoJSON FeatureCollection of row lines")
        _check_crs_member(p, doc.get("crs"))
        features = doc.get("features")
        if not isinstance(features, list):
            raise RowMapError(f"{p}: the FeatureCollection has no 'features' list")
        rows: dict[str, list[Part]] = {}
        where_seen: dict[str, int] = {}
        for i, feat in enumerate(features):
            what = f"{p}: feature {i}"
            if not isinstance(feat, dict):
                raise RowMapError(f"{what}: not a GeoJSON Feature object")
            row_id = _row_id(what, feat.get("properties"))
            if row_id in where_seen:
                raise RowMapError(
                    f"{what}: row_id {row_id!r} is also feature {where_seen[row_id]}'s; "
                    "give each row one feature (a MultiLineString for a row in pieces)"
                )
            where_seen[row_id] = i
            rows[row_id] = _parts(f"{what} (row {row_id})", feat.get("geometry"))
        return cls(rows, source=str(p))

    @property
    def row_ids(self) -> list[str]:
        """The rows, in the map's order."""
        return list(self._ids)

    def __contains__(self, row_id: object) -> bool:
        return row_id in self._lengths

    def __len__(self) -> int:
        return len(self._ids)

    def length_m(self, row_id: str) -> float:
        """A row's length in metres (all its parts).

        Raises:
            KeyError: The map has no such row.
        """
        try:
            return self._lengths[row_id]
        except KeyError:
            raise KeyError(f"{self.source}: no row {row_id!r} in the row map") from None

    def geometry(self, row_id: str) -> Any:
        """A row's shapely (Multi)LineString in local metres (see :meth:`to_local`).

        Raises:
            KeyError: The map has no such row.
        """
        self.length_m(row_id)
        return self._geoms[self._ids.index(row_id)]

    def to_local(self, lat: ArrayLike, lon: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions in the map's local metric frame.

        Args:
            lat: Latitudes in degrees.
            lon: Longitudes in degrees, the same shape.

        Returns:
            ``(x_m, y_m)``: metres east and north of the map's centre (NaN where the input is NaN).
        """
        la = np.asarray(lat, dtype=np.float64)
        lo = np.asarray(lon, dtype=np.float64)
        x, y = self._to_local.transform(lo, la)
        return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def assign(
        self, lat: ArrayLike, lon: ArrayLike, tolerance_m: float
    ) -> tuple[list[str | None], NDArray[np.float64], NDArray[np.float64]]:
        """The nearest row of each position, when it is within ``tolerance_m``.

        Args:
            lat: Latitudes in degrees (NaN: no position).
            lon: Longitudes in degrees.
            tolerance_m: The farthest a position may be from a row's line and still be in that row.

        Returns:
            ``(row_ids, distance_m, along_m)``, one entry per position: the row (``None`` when no row is
            within the tolerance, e.g. on the headland, or without a position); the distance to the
            nearest row's line (also when it is beyond the tolerance; NaN without a position); and how
            far along the assigned row the position lies, from the line's first point (NaN when
            unassigned).

        Raises:
            ValueError: ``tolerance_m`` is negative or not finite, or ``lat`` and ``lon`` differ in length.
        """
        if not (math.isfinite(tolerance_m) and tolerance_m >= 0):
            raise ValueError(f"the GNSS tolerance must be a distance of 0 m or more, not {tolerance_m}")
        la = np.asarray(lat, dtype=np.float64).reshape(-1)
        lo = np.asarray(lon, dtype=np.float64).reshape(-1)
        if la.shape != lo.shape:
            raise ValueError(f"{len(la)} latitudes but {len(lo)} longitudes")
        n = len(la)
        distance = np.full(n, np.nan)
        along = np.full(n, np.nan)
        rows: list[str | None] = [None] * n
        ok = np.flatnonzero(np.isfinite(la) & np.isfinite(lo))
        if len(ok) == 0:
            return rows, distance, along
        x, y = self.to_local(la[ok], lo[ok])
        points = shapely.points(x, y)
        (src, hit), dist = self._tree.query_nearest(points, return_distance=True, all_matches=False)
        src = np.asarray(src, dtype=np.intp)
        hit = np.asarray(hit, dtype=np.intp)
        dist = np.asarray(dist, dtype=np.float64)
        distance[ok[src]] = dist
        inside = dist <= tolerance_m
        src, hit = src[inside], hit[inside]
        along[ok[src]] = shapely.line_locate_point(self._geoms[hit], points[src])
        for i, h in zip(ok[src].tolist(), hit.tolist(), strict=True):
            rows[i] = self._ids[h]
        return rows, distance, along

    def __repr__(self) -> str:
        return f"RowMap({self.source!r}, {len(self._ids)} rows)"


def _check_lonlat(source: str, coords: NDArray[np.float64]) -> None:
    """RowMapError unless every coordinate is a finite lon/lat and the rows span less than a degree."""
    if len(coords) == 0:
        raise RowMapError(f"{source}: the rows have no coordinates")
    lon, lat = coords[:, 0], coords[:, 1]
    hint = "export the row map in WGS 84 lon/lat (EPSG:4326), as GeoJSON requires"
    if not np.isfinite(coords).all():
        raise RowMapError(f"{source}: a coordinate is not a finite number; {hint}")
    if (np.abs(lon) > 180).any() or (np.abs(lat) > 90).any():
        raise RowMapError(
            f"{source}: coordinates such as ({lon[0]:.6g}, {lat[0]:.6g}) are not lon/lat (projected?); {hint}"
        )
    span = max(float(np.ptp(lon)), float(np.ptp(lat)))
    if span > _MAX_SPAN_DEG:
        raise RowMapError(
            f"{source}: the rows span {span:.3g} degrees, too far for one vineyard; "
            f"are the coordinates lon/lat? {hint}"
        )


def _check_crs_member(path: Path, crs: object) -> None:
    """RowMapError when an old-style GeoJSON ``crs`` member names a CRS other than WGS 84 lon/lat."""
    if crs is None:
        return
    name = ""
    if isinstance(crs, dict) and isinstance(crs.get("properties"), dict):
        name = str(crs["properties"].get("name", ""))
    if not any(name.upper().endswith(ok) for ok in _LONLAT_CRS):
        raise RowMapError(
            f"{path}: the map's 'crs' is {name or repr(crs)}, not WGS 84 lon/lat; "
            "export the row map in WGS 84 (EPSG:4326), as GeoJSON requires"
        )


def _row_id(what: str, props: object) -> str:
    """A feature's ``row_id`` property as text; RowMapError when it is missing or not text or a number."""
    value = props.get("row_id") if isinstance(props, dict) else None
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        keys = ", ".join(sorted(props)) if isinstance(props, dict) and props else "none"
        raise RowMapError(f"{what}: no row_id property (text or number; properties: {keys}); name its row")
    if isinstance(value, float):
        if not math.isfinite(value):
            raise RowMapError(f"{what}: row_id {value} is not a row name; name its row")
        text = str(int(value)) if value.is_integer() else repr(value)
    else:
        text = str(value).strip()
    if not text:
        raise RowMapError(f"{what}: empty row_id; name its row")
    return text


def _point(what: str, c: object) -> tuple[float, float]:
    """One GeoJSON position as ``(lon, lat)``."""
    if (
        not isinstance(c, list)
        or len(c) < 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in c[:2])
    ):
        raise RowMapError(f"{what}: a position is {c!r}, not [lon, lat]")
    return float(c[0]), float(c[1])


def _parts(what: str, geom: object) -> list[Part]:
    """A feature's line parts as lists of ``(lon, lat)``; RowMapError for other geometries."""
    kind = geom.get("type") if isinstance(geom, dict) else None
    if kind not in ("LineString", "MultiLineString") or not isinstance(geom, dict):
        raise RowMapError(
            f"{what}: geometry is {kind or 'missing'}, not a LineString or MultiLineString; "
            "draw each row as a line along it"
        )
    coords = geom.get("coordinates")
    lines = [coords] if kind == "LineString" else coords
    if not isinstance(lines, list) or not lines or not all(isinstance(line, list) for line in lines):
        raise RowMapError(f"{what}: the {kind} has no coordinates")
    parts: list[Part] = []
    for line in lines:
        part = [_point(what, c) for c in line]
        if len(part) < 2:
            raise RowMapError(f"{what}: a line needs at least two positions")
        parts.append(part)
    return parts
