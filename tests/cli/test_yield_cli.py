"""``agrisort-logs yield``: processed folders in, the per-row yield out (markdown, JSON, Parquet)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from pyproj import Geod

from agrisort_logs.cli import yieldcmd
from agrisort_logs.cli.common import USER_ERRORS, Parser, print_error
from agrisort_logs.count.bunches import BUNCHES_SCHEMA, build_bunches
from agrisort_logs.count.yields import METADATA_SETTINGS, YIELD_SCHEMA, write_table
from agrisort_logs.write.tables import TRACKS_SCHEMA

CAM = "/camera/color/image_raw"
GEOD = Geod(ellps="WGS84")


def run_yield(argv: Sequence[str]) -> int:
    """What ``agrisort-logs yield ...`` does: the subcommand's parser and main's error handling."""
    parser = Parser(prog="agrisort-logs")
    yieldcmd.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["yield", *argv])
    try:
        return int(args.run(args))
    except USER_ERRORS as err:
        print_error(err)
        return 2


def tracks(recording: str, rows: dict[str | None, int], with_depth: bool = True) -> pa.Table:
    """A tracks table: for each row id, that many bunches, each matched in 3 frames and coasting in 1."""
    out: list[dict[str, Any]] = []
    tid = 0
    for row_id, n in rows.items():
        for _ in range(n):
            tid += 1
            for k in range(4):
                frame = tid * 10 + k
                out.append(
                    {
                        "recording": recording,
                        "image_topic": CAM,
                        "frame_index": frame,
                        "stamp_ns": frame * 50_000_000,
                        "track_id": tid,
                        "x": 10.0,
                        "y": 20.0,
                        "w": 30.0,
                        "h": 40.0,
                        "score": 0.0 if k == 3 else 0.5 + 0.1 * k,
                        "state": "coasting" if k == 3 else "matched",
                        "row_x": 1.0,
                        "row_y": 2.0,
                        "row_id": row_id,
                        "depth_m": 0.9 if with_depth else None,
                        "width_cm": 6.0 if with_depth else None,
                        "height_cm": 11.0 if with_depth else None,
                    }
                )
    schema = pa.schema([*TRACKS_SCHEMA, pa.field("row_id", pa.string())])
    return pa.Table.from_pylist(out, schema=schema)


def processed(out: Path, recording: str, rows: dict[str | None, int], with_depth: bool = True) -> Path:
    """A processed recording's folder, as process leaves it: summary, tracks and bunches."""
    folder = out / recording
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text("{}", encoding="utf-8")
    t = tracks(recording, rows, with_depth)
    pq.write_table(t, folder / "tracks.parquet")
    write_table(build_bunches(t, recording=recording), folder / "bunches.parquet", {"recording": recording})
    return folder


def printed_json(capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    payload: dict[str, Any] = json.loads(capsys.readouterr().out)
    return payload


def counts(payload: dict[str, Any]) -> dict[str | None, int]:
    return {r["row_id"]: r["bunches"] for r in payload["rows"]}


def test_two_folders_add_up(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path / "out", "walk-a", {"1": 3, "2": 2, None: 1})
    b = processed(tmp_path / "out", "walk-b", {"2": 4, "3": 1})
    results = {}
    for name, argv in {"each": [str(a), str(b)], "parent": [str(tmp_path / "out")]}.items():
        assert run_yield([*argv, "--json"]) == 0
        results[name] = printed_json(capsys)
    assert results["each"] == results["parent"]
    payload = results["each"]
    assert counts(payload) == {"1": 3, "2": 6, "3": 1, None: 1}
    assert payload["bunches"] == 11 and payload["unassigned"] == 1
    two = next(r for r in payload["rows"] if r["row_id"] == "2")
    assert two["recordings"] == ["walk-a", "walk-b"]
    assert two["median_width_cm"] == 6.0 and two["median_distance_m"] == 0.9


def test_markdown_by_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path, "walk-a", {"1": 2, "10": 1, "2": 1})
    assert run_yield([str(a)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| row | bunches |")
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["1", "2", "10", "total"]
    assert lines[-1].startswith("| total | 4 |")


def test_missing_depth_is_null(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path, "walk-a", {"1": 2}, with_depth=False)
    assert run_yield([str(a), "--json"]) == 0
    (row,) = printed_json(capsys)["rows"]
    assert row["median_width_cm"] is None and row["median_distance_m"] is None


def test_write_merged_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    processed(tmp_path / "out", "walk-a", {"1": 3, None: 1})
    processed(tmp_path / "out", "walk-b", {"1": 2, "2": 2})
    dest = tmp_path / "season"
    assert run_yield([str(tmp_path / "out"), "--write", str(dest)]) == 0
    assert "season" in capsys.readouterr().err
    merged = pq.read_table(dest / "bunches.parquet")
    assert merged.num_rows == 8
    assert merged.schema.remove_metadata() == BUNCHES_SCHEMA
    assert sorted(set(merged.column("recording").to_pylist())) == ["walk-a", "walk-b"]
    table = pq.read_table(dest / "yield.parquet")
    assert table.schema.remove_metadata() == YIELD_SCHEMA
    assert dict(
        zip(table.column("row_id").to_pylist(), table.column("bunches").to_pylist(), strict=True)
    ) == {
        "1": 5,
        "2": 2,
        None: 1,
    }
    settings = json.loads(table.schema.metadata[METADATA_SETTINGS.encode()])
    assert settings["command"] == "yield" and len(settings["inputs"]) == 2


def test_row_map_gives_bunches_per_metre(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lon_b, lat_b, _ = GEOD.fwd(11.1, 46.0, 0.0, 50.0)
    geom = {"type": "LineString", "coordinates": [[11.1, 46.0], [lon_b, lat_b]]}
    rows = {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "properties": {"row_id": 1}, "geometry": geom}],
    }
    (tmp_path / "rows.geojson").write_text(json.dumps(rows), encoding="utf-8")
    a = processed(tmp_path / "out", "walk-a", {"1": 10})
    assert run_yield([str(a), "--json", "--row-map", str(tmp_path / "rows.geojson")]) == 0
    (row,) = printed_json(capsys)["rows"]
    assert row["row_length_m"] == pytest.approx(50.0, rel=0.005)
    assert row["bunches_per_m"] == pytest.approx(0.2, rel=0.005)


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("agrisort-logs: error: ")
    return err


def test_processed_folder_without_bunches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path / "out", "walk-a", {"1": 1})
    (a / "bunches.parquet").unlink()
    assert run_yield([str(a)]) == 2
    err = one_line_error(capsys)
    assert str(a) in err and "process it first" in err


def test_folder_of_folders_with_one_unprocessed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    processed(tmp_path / "out", "walk-a", {"1": 1})
    old = processed(tmp_path / "out", "walk-old", {"1": 1})
    (old / "bunches.parquet").unlink()
    (tmp_path / "out" / "notes").mkdir()  # not a processed folder: ignored
    assert run_yield([str(tmp_path / "out")]) == 2
    err = one_line_error(capsys)
    assert "walk-old has no bunches.parquet" in err and "process it first" in err


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        pytest.param(lambda p: p / "nope", "no such folder", id="missing"),
        pytest.param(lambda p: p, "no bunches.parquet here or in its sub-folders", id="empty-folder"),
    ],
)
def test_nothing_to_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make: Any, expected: str
) -> None:
    assert run_yield([str(make(tmp_path))]) == 2
    assert expected in one_line_error(capsys)


def test_same_folder_twice_counts_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path / "out", "walk-a", {"1": 2})
    assert run_yield([str(a), str(tmp_path / "out"), "--json"]) == 0
    assert counts(printed_json(capsys)) == {"1": 2}


def test_a_recording_in_two_folders_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path / "run1", "walk-a", {"1": 2})
    b = processed(tmp_path / "run2", "walk-a", {"1": 2})
    assert run_yield([str(a), str(b)]) == 2
    err = one_line_error(capsys)
    assert str(a) in err and str(b) in err and "counted twice" in err


@pytest.mark.parametrize("into", ["processed", "parent"])
def test_write_into_an_input_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], into: str
) -> None:
    a = processed(tmp_path / "out", "walk-a", {"1": 2})
    before = (a / "bunches.parquet").read_bytes()
    dest = a if into == "processed" else tmp_path / "out"
    assert run_yield([str(tmp_path / "out"), "--write", str(dest)]) == 2
    assert "is an input folder" in one_line_error(capsys)
    assert (a / "bunches.parquet").read_bytes() == before
    assert not (dest / "yield.parquet").exists() and not (tmp_path / "out" / "bunches.parquet").exists()


def test_not_a_bunches_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = processed(tmp_path, "walk-a", {"1": 2})
    pq.write_table(pa.table({"x": [1]}), a / "bunches.parquet")
    assert run_yield([str(a)]) == 2
    err = one_line_error(capsys)
    assert "bunches.parquet: not a bunches table" in err
