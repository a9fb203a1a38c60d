"""The batch's inputs: recordings named, folders searched, manifests (CSV, YAML); the fingerprint."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from agrisort_logs.batch import BatchInputError, BatchItem, ManifestError, gather_inputs, read_manifest
from agrisort_logs.batch.fingerprint import fingerprint, outputs_complete
from agrisort_logs.pipeline.process import ProcessOptions
from agrisort_logs.pipeline.sensors import RowOptions
from tracker import TrackerConfig


def _names(items: list[BatchItem], root: Path) -> list[str]:
    return [str(i.path.relative_to(root)) for i in items]


@pytest.mark.slow
def test_folders_are_searched_recursively_a_bag_folder_is_one_recording(recs: Path, tmp_path: Path) -> None:
    items = gather_inputs([recs], tmp_path / "out")
    assert _names(items, recs) == ["a.mcap", "b.mcap", "bad.mcap", "c.mcap", "e", "sub/d.mcap"]


def test_the_output_folder_hidden_folders_and_processed_folders_are_not_searched(tmp_path: Path) -> None:
    root = tmp_path / "in"
    for rel in ("x.mcap", "out/y/annotated.mcap", ".hidden/z.mcap", "done/annotated.mcap", "r.BAG"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(b"")
    (root / "done" / "summary.json").write_text("{}")
    (root / "done" / "tracks.parquet").write_bytes(b"")
    (root / "bag").mkdir()
    (root / "bag" / "metadata.yaml").write_text("")
    (root / "bag" / "bag_0.mcap").write_bytes(b"")
    items = gather_inputs([root], root / "out")
    assert _names(items, root) == ["bag", "r.BAG", "x.mcap"]


def test_each_recording_once_in_the_order_given(recs: Path, tmp_path: Path) -> None:
    items = gather_inputs([recs / "c.mcap", recs, recs / "a.mcap"], tmp_path)
    assert _names(items, recs)[:3] == ["c.mcap", "a.mcap", "b.mcap"]
    assert len(items) == 6


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p / "missing.mcap", "no such file or folder"),
        (lambda p: p / "notes.txt", "not a recording"),
        (lambda p: p / "empty", "no recordings found"),
    ],
)
def test_bad_inputs_are_usage_errors(tmp_path: Path, make: object, message: str) -> None:
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BatchInputError, match=message):
        gather_inputs([make(tmp_path)], tmp_path / "out")  # type: ignore[operator]


def test_csv_manifest_paths_relative_to_it_with_row_options(recs: Path, tmp_path: Path) -> None:
    rows = tmp_path / "m" / "rows.csv"
    rows.parent.mkdir()
    rows.write_text("recording,row_id,start,end\n")
    rel = os.path.relpath(recs, rows.parent)
    manifest = rows.parent / "list.csv"
    manifest.write_text(
        "path,row_id,rows,camera_side,depth_topic\n"
        "# a comment line\n"
        f"{rel}/a.mcap,R1,,left,\n"
        f"{rel}/b.mcap,,rows.csv,,\n"
        f"{rel}/sub,R2,,,\n"
    )
    items = read_manifest(manifest)
    assert [i.path.resolve() for i in items] == [
        (recs / "a.mcap").resolve(),
        (recs / "b.mcap").resolve(),
        (recs / "sub" / "d.mcap").resolve(),
    ]
    base = RowOptions(row_topic="/row")
    a, b, d = (i.row_options(base) for i in items)
    assert (a.row_id, a.camera_side, a.row_topic, a.depth_topic) == ("R1", "left", "/row", None)
    assert b.rows_csv is not None and b.rows_csv.resolve() == rows.resolve() and b.row_id is None
    assert d.row_id == "R2"
    assert "line 3" in items[0].source


def test_yaml_manifest_list_or_mapping(recs: Path, tmp_path: Path) -> None:
    manifest = tmp_path / "list.yaml"
    manifest.write_text(
        f"recordings:\n  - {recs / 'a.mcap'}\n  - path: {recs / 'e'}\n    row_id: 7\n    depth_topic: ''\n"
    )
    a, e = read_manifest(manifest)
    assert a.rows == {} and e.path == recs / "e"
    assert e.row_options(RowOptions()).row_id == "7"
    assert e.row_options(RowOptions()).depth_topic == ""  # YAML's '' is "no depth", as on the command line


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("path,row\nx.mcap,1\n", "unknown key"),
        ("row_id\n1\n", "no header row with a path column"),
        ("path,row_id\nmissing.mcap,1\n", "no such recording"),
        ("path,row_id\n{a},1,extra\n", "more cells"),
        ("path,row_map\n{a},nowhere.geojson\n", "no such file"),
        ("path,row_map,gnss_topic\n{a},{map},\n", "needs a gnss_topic"),
        ("path,camera_side\n{a},up\n", "left or right"),
    ],
)
def test_bad_manifests_name_the_line(recs: Path, tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "map.geojson").write_text("{}")
    manifest = tmp_path / "m.csv"
    manifest.write_text(text.format(a=recs / "a.mcap", map=tmp_path / "map.geojson"))
    with pytest.raises(ManifestError, match=message):
        for item in read_manifest(manifest):
            item.row_options(RowOptions())


def test_bad_yaml_manifests(tmp_path: Path) -> None:
    m = tmp_path / "m.yaml"
    cases = (("a: [", "not YAML"), ("a: 1\n", "expected a list"), ("- [1]\n", "expected a path"))
    for text, message in cases:
        m.write_text(text)
        with pytest.raises(ManifestError, match=message):
            read_manifest(m)


def test_fingerprint_follows_content_time_and_settings(tmp_path: Path) -> None:
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"x" * (3 << 20))
    opts = ProcessOptions()
    fp = fingerprint(rec, opts)
    assert fingerprint(rec, ProcessOptions(progress=True, decode_workers=3)) == fp  # speed, not outputs
    assert fingerprint(rec, ProcessOptions(config=TrackerConfig.preset("default", min_score=0.3))) != fp
    assert fingerprint(rec, ProcessOptions(rows=RowOptions(row_id="R9"))).settings != fp.settings
    st = rec.stat()
    os.utime(rec, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    moved = fingerprint(rec, opts)
    assert moved.input != fp.input and moved.settings == fp.settings
    assert moved.differs(fp.as_dict()) == "the recording changed"
    assert fp.differs(fp.as_dict()) == ""
    with rec.open("r+b") as fh:  # the same size and time, other bytes near the end
        fh.seek((3 << 20) - 10)
        fh.write(b"y")
    os.utime(rec, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    assert fingerprint(rec, opts).input != moved.input


def test_outputs_complete_needs_every_listed_file(tmp_path: Path) -> None:
    folder = tmp_path / "rec"
    folder.mkdir()
    assert not outputs_complete(folder)
    (folder / "summary.json").write_text('{"outputs": {"tracks": "/elsewhere/rec/tracks.parquet"}}')
    assert not outputs_complete(folder)
    (folder / "tracks.parquet").write_bytes(b"")
    assert outputs_complete(folder)
    (folder / "summary.json").write_text("{not json")
    assert not outputs_complete(folder)
