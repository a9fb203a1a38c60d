"""Tracks out of processed outputs: MOT results from tracks.parquet and annotated.mcap scored with eval, CVAT
exports as ground truth, and the tracks drawn into an MP4 read back with OpenCV."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SHARED
from videoprobe import probe, top_atoms

from agrisort_logs.demo import run_demo
from agrisort_logs.evaluate import EvalReport, evaluate
from agrisort_logs.mot import read_results
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.rosmsgs import track_color
from converters.annotated import annotated_to_mot
from converters.convert import ConvertOptions, convert
from converters.cvat import cvat_to_mot
from converters.errors import ConversionError, CvatExportError, TracksSourceError
from converters.recording import sequence_to_recording
from converters.render import render_tracks
from tracker import TrackerConfig

pytestmark = pytest.mark.slow  # processed recordings drawn into MP4s and scored

TUD = SHARED / "reference" / "motmetrics"


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, EvalReport]:
    """The demo run end to end (default preset): its folder and its own scores (from tracks.parquet)."""
    out = tmp_path_factory.mktemp("demo")
    report = run_demo(out, ProcessOptions(progress=False), io.StringIO())
    return out, report


@pytest.fixture(scope="module")
def paper(demo: tuple[Path, EvalReport]) -> Path:
    """The demo recording processed with the paper's preset (no backfilled boxes)."""
    out, _ = demo
    summary = process_recording(
        out / "recordings" / "demo_row.mcap",
        out / "paper",
        ProcessOptions(config=TrackerConfig.preset("paper"), progress=False),
    )
    return Path(summary.outputs["tracks"]).parent


def _scores(report: EvalReport) -> tuple[float, ...]:
    c = report.combined
    return (c.mota, c.idf1, c.hota, c.fp, c.fn, c.ids, c.mt, c.ml, c.gt_ids, c.track_ids)


def _rows(path: Path) -> dict[tuple[int, int], np.ndarray]:
    return {(int(r[0]), int(r[1])): r[2:7] for r in read_results(path)}


def test_tracks_parquet_to_mot_scores_as_the_demo(demo: tuple[Path, EvalReport], tmp_path: Path) -> None:
    out, report = demo
    processed = out / "processed" / "demo_row"
    for src in (processed, processed / "tracks.parquet"):
        result = convert(src, tmp_path / src.name / "DemoRow.txt")
        assert result.target == "mot" and result.details["rows"] > 0
        assert _scores(evaluate(out / "sequences" / "DemoRow", tmp_path / src.name)) == _scores(report)


def test_annotated_mcap_to_mot(demo: tuple[Path, EvalReport], paper: Path, tmp_path: Path) -> None:
    """The tracks topic holds each frame's tracks, those backfilled into it included: the parquet's rows."""
    out, _ = demo
    gt = out / "sequences" / "DemoRow"
    for folder in (out / "processed" / "demo_row", paper):
        (tmp_path / "table").mkdir(exist_ok=True)
        (tmp_path / "topic").mkdir(exist_ok=True)
        convert(folder / "tracks.parquet", tmp_path / "table" / "DemoRow.txt")
        n = annotated_to_mot(folder / "annotated.mcap", tmp_path / "topic" / "DemoRow.txt")
        table, topic = _rows(tmp_path / "table" / "DemoRow.txt"), _rows(tmp_path / "topic" / "DemoRow.txt")
        assert n == len(topic) > 0 and set(topic) == set(table)
        assert max(float(np.abs(table[k] - topic[k]).max()) for k in topic) <= 0.011  # both rounded to 0.01
        kept = [
            f"{f},{i},{','.join(f'{v:.2f}' for v in table[f, i][:4])},{table[f, i][4]:.4f},-1,-1,-1\n"
            for f, i in sorted(topic)
        ]
        (tmp_path / "same").mkdir(exist_ok=True)
        (tmp_path / "same" / "DemoRow.txt").write_text("".join(kept))
        assert _scores(evaluate(gt, tmp_path / "topic")) == _scores(evaluate(gt, tmp_path / "same"))


def _cvat_rows(gt: Path) -> list[str]:
    """TUD ground truth as CVAT writes MOT 1.1 (Datumaro's mot_seq_gt): floats, flag, class, visibility."""
    rows = np.loadtxt(gt, delimiter=",", ndmin=2)
    return [f"{int(r[0])},{int(r[1])},{r[2]:.1f},{r[3]:.1f},{r[4]:.1f},{r[5]:.1f},1,1,1.0\n" for r in rows]


def _zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in files.items():
            z.writestr(name, data)
    return path


@pytest.mark.skipif(not TUD.is_dir(), reason="../shared/reference/motmetrics is absent")
def test_a_cvat_export_scores_a_tracker_as_py_motmetrics_expects(tmp_path: Path) -> None:
    rows = _cvat_rows(TUD / "TUD-Campus" / "gt.txt")
    extra = ["3,-1,10.0,10.0,20.0,20.0,1,1,1.0\n", "4,99,10.0,10.0,20.0,20.0,1,2,1.0\n"]  # a shape, a car
    export = _zip(
        tmp_path / "task_tud.zip",
        {"gt/gt.txt": "".join(rows + extra).encode(), "gt/labels.txt": b"pedestrian\ncar"},
    )
    result = convert(export, tmp_path / "gt" / "TUD-Campus", options=ConvertOptions(label="pedestrian"))
    assert result.target == "mot-gt"
    assert result.details["rows"] == len(rows) and result.details["untracked"] == 1
    assert result.details["other_labels"] == 1 and result.details["labels"] == ["pedestrian", "car"]
    results = tmp_path / "results"
    results.mkdir()
    (results / "TUD-Campus.txt").write_bytes((TUD / "TUD-Campus" / "test.txt").read_bytes())
    c = evaluate(tmp_path / "gt" / "TUD-Campus", results).combined
    assert (round(c.mota, 6), round(c.idf1, 6), round(c.hota, 6)) == (0.526462, 0.557659, 0.391397)
    assert (c.fp, c.fn, c.ids, c.mt, c.ml) == (13, 150, 7, 1, 1)


def test_a_cvat_folder_with_frames(tmp_path: Path) -> None:
    export = tmp_path / "unzipped" / "task"
    (export / "gt").mkdir(parents=True)
    (export / "img1").mkdir()
    for k in range(1, 4):
        cv2.imwrite(str(export / "img1" / f"{k:06d}.jpg"), np.full((40, 60, 3), 40 * k, np.uint8))
    (export / "gt" / "gt.txt").write_text("1,1,5.0,5.0,10.0,10.0,1,1,1.0\n2,1,6.0,5.0,10.0,10.0,0,1,0.5\n")
    info = cvat_to_mot(export, tmp_path / "Row7", fps=15)
    assert (info.rows, info.tracks, info.images, info.frames) == (2, 1, 3, 3)
    assert info.labels[0] == "pedestrian"  # no labels.txt: MOT's own classes
    ini = (tmp_path / "Row7" / "seqinfo.ini").read_text()
    assert "seqLength=3" in ini and "imWidth=60" in ini and "frameRate=15" in ini and "name=Row7" in ini
    assert (tmp_path / "Row7" / "gt" / "gt.txt").read_text().splitlines()[1] == "2,1,6,5,10,10,0,1,0.5"
    again = cvat_to_mot(export, tmp_path / "Row7")  # an earlier ground truth is replaced
    assert again.rows == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Row7", "unzipped"]


def test_bad_cvat_exports(tmp_path: Path) -> None:
    with pytest.raises(CvatExportError, match=r"no gt/gt\.txt"):
        cvat_to_mot(_zip(tmp_path / "a.zip", {"annotations.xml": b"<x/>"}), tmp_path / "A")
    with pytest.raises(CvatExportError, match="line 2"):
        cvat_to_mot(_zip(tmp_path / "b.zip", {"gt/gt.txt": b"1,1,1,1,5,5,1,1,1\nx,1,1\n"}), tmp_path / "B")
    for k, row in enumerate((b"1000000000000,1,1,1,5,5,1,1,1\n", b"1,100000000000000000000,1,1,5,5,1,1,1\n")):
        with pytest.raises(CvatExportError, match="line 2"):  # a frame or a track id no scorer can hold
            cvat_to_mot(
                _zip(tmp_path / f"big{k}.zip", {"gt/gt.txt": b"1,1,1,1,5,5,1,1,1\n" + row}), tmp_path / "G"
            )
    with pytest.raises(CvatExportError, match="without a track"):
        cvat_to_mot(_zip(tmp_path / "c.zip", {"gt/gt.txt": b"1,-1,1,1,5,5,1,1,1\n"}), tmp_path / "C")
    with pytest.raises(CvatExportError, match="no label 'grape'"):
        cvat_to_mot(
            _zip(tmp_path / "d.zip", {"gt/gt.txt": b"1,1,1,1,5,5,1,1,1\n"}), tmp_path / "D", label="grape"
        )
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(CvatExportError, match="holds other files"):
        cvat_to_mot(_zip(tmp_path / "e.zip", {"gt/gt.txt": b"1,1,1,1,5,5,1,1,1\n"}), tmp_path / "mine")
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def _outline_pixel(tracks: Path, frame: int) -> tuple[int, int, int]:
    """(row, column, track id) of a point in the middle of the top edge of a matched track's box."""
    t = pq.read_table(tracks).to_pylist()
    rows = [
        r for r in t if r["frame_index"] == frame and r["state"] == "matched" and r["w"] > 40 and r["y"] > 30
    ]
    r = max(rows, key=lambda r: r["w"])
    return round(r["y"]), round(r["x"] + r["w"] / 2), int(r["track_id"])


def test_the_tracks_drawn_into_an_mp4(demo: tuple[Path, EvalReport], tmp_path: Path) -> None:
    out, _ = demo
    processed = out / "processed" / "demo_row"
    info = render_tracks(processed, tmp_path / "tracks.mp4", frame=40, png=tmp_path / "f40.png")
    got = probe(tmp_path / "tracks.mp4")  # what browsers, Slack and phones play
    assert (got.codec, got.tag, got.pix_fmt) == ("h264", "avc1", "yuv420p")
    assert top_atoms(tmp_path / "tracks.mp4").index("moov") < top_atoms(tmp_path / "tracks.mp4").index("mdat")
    cap = cv2.VideoCapture(str(tmp_path / "tracks.mp4"))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    images = len(list((out / "sequences" / "DemoRow" / "img1").glob("*.jpg")))
    assert info.frames == len(frames) == images and (info.width, info.height) == (960, 540)
    assert abs(info.fps - 15.0) < 1e-3 and info.undecodable == 0
    y, x, tid = _outline_pixel(processed / "tracks.parquet", 40)
    want = np.array([round(255 * c) for c in reversed(track_color(tid))])
    png = cv2.imread(str(tmp_path / "f40.png"))
    assert min(int(np.abs(png[yy, x].astype(int) - want).max()) for yy in (y - 1, y, y + 1)) <= 1  # lossless
    video = frames[40]
    assert min(int(np.abs(video[yy, x].astype(int) - want).max()) for yy in (y - 1, y, y + 1)) <= 48  # H.264
    plain = cv2.imread(str(out / "sequences" / "DemoRow" / "img1" / "000041.jpg"))
    assert int(np.abs(plain[y, x].astype(int) - want).max()) > 48  # the colour is the drawing's


def test_the_tracks_of_a_table_drawn_on_the_recording(demo: tuple[Path, EvalReport], tmp_path: Path) -> None:
    out, _ = demo
    tracks = out / "processed" / "demo_row" / "tracks.parquet"
    result = convert(
        out / "recordings" / "demo_row.mcap",
        tmp_path / "small.mp4",
        options=ConvertOptions(tracks=tracks, width=480, frame=40, png=tmp_path / "small.png"),
    )
    assert result.details["frames"] == 150 and (result.details["width"], result.details["height"]) == (
        480,
        270,
    )
    y, x, tid = _outline_pixel(tracks, 40)
    png = cv2.imread(str(tmp_path / "small.png"))
    want = np.array([round(255 * c) for c in reversed(track_color(tid))])
    near = png[y // 2 - 1 : y // 2 + 2, x // 2].astype(int)
    assert int(np.abs(near - want).max(axis=1).min()) <= 1


def test_render_refusals(demo: tuple[Path, EvalReport], tmp_path: Path) -> None:
    out, _ = demo
    with pytest.raises(TracksSourceError, match="no <image topic>/agrisort/annotations"):
        render_tracks(out / "recordings" / "demo_row.mcap", tmp_path / "x.mp4")
    with pytest.raises(ConversionError, match=r"\.mp4 name"):
        render_tracks(out / "processed" / "demo_row", tmp_path / "x.gif")
    with pytest.raises(ConversionError, match="no frame 999"):
        render_tracks(out / "processed" / "demo_row", None, frame=999, png=tmp_path / "x.png")
    with pytest.raises(ConversionError, match="--width does not apply"):
        convert(out / "processed" / "demo_row", tmp_path / "x.txt", options=ConvertOptions(width=100))
    assert list(tmp_path.iterdir()) == []


def test_a_ros1_input_annotated_bag(demo_seq: Path, tmp_path: Path) -> None:
    """annotated.bag (ROS 1: the track id is in results[0].id) gives the same tracks and frames."""
    rec = sequence_to_recording(demo_seq, tmp_path / "row.bag", fmt="ros1").path
    summary = process_recording(rec, tmp_path / "out", ProcessOptions(progress=False))
    folder = Path(summary.outputs["tracks"]).parent
    assert (folder / "annotated.bag").is_file()
    annotated_to_mot(folder / "annotated.bag", tmp_path / "topic" / "DemoRow.txt")
    convert(folder / "tracks.parquet", tmp_path / "table" / "DemoRow.txt")
    topic, table = _rows(tmp_path / "topic" / "DemoRow.txt"), _rows(tmp_path / "table" / "DemoRow.txt")
    assert len(topic) > 100 and set(topic) <= set(table)
    info = render_tracks(folder, tmp_path / "row.mp4", width=320)
    assert info.frames == 60 and (info.width, info.height) == (320, 180)
