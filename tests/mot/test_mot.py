"""Tests for agrisort_logs.mot: MOTChallenge sequence folders, detections and results files."""

from __future__ import annotations

import logging
import re
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from agrisort_logs.errors import AgrisortLogsError, DetectionFileError, SequenceError
from agrisort_logs.mot import (
    FrameDetections,
    find_sequences,
    frame_paths,
    read_detections,
    read_results,
    read_sequence_info,
    write_results,
)

# frame, id, x, y, w, h, score (MOT det.txt: id is -1, then three unused columns)
DETECTIONS = [
    (3, -1, 10.0, 20.0, 30.0, 40.0, 0.9),
    (1, -1, 1.5, 2.5, 10.0, 12.0, 0.8),
    (1, -1, 100.0, 50.0, 20.0, 25.0, 0.35),
    (3, -1, 0.0, 0.0, 5.0, 5.0, 0.1),
    (2, -1, 60.25, 30.75, 8.5, 9.25, 0.55),
    (3, -1, 40.0, 10.0, 6.0, 7.0, 0.6),
]


def seqinfo(
    name: str = "seqA",
    rate: float = 10,
    length: int = 4,
    width: int = 64,
    height: int = 48,
    im_dir: str = "img1",
    im_ext: str = ".jpg",
) -> str:
    return (
        "[Sequence]\n"
        f"name={name}\nimDir={im_dir}\nframeRate={rate}\nseqLength={length}\n"
        f"imWidth={width}\nimHeight={height}\nimExt={im_ext}\n"
    )


def make_sequence(
    root: Path,
    name: str = "seqA",
    length: int = 4,
    width: int = 64,
    height: int = 48,
    rate: float = 10,
    detections: list[tuple[float, ...]] | None = None,
) -> Path:
    seq = root / name
    (seq / "img1").mkdir(parents=True)
    (seq / "det").mkdir()
    (seq / "seqinfo.ini").write_text(seqinfo(name, rate, length, width, height), encoding="utf-8")
    rng = np.random.default_rng(len(name))
    for k in range(1, length + 1):
        img = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        assert cv2.imwrite(str(seq / "img1" / f"{k:06d}.jpg"), img)
    rows = DETECTIONS if detections is None else detections
    (seq / "det" / "det.txt").write_text(
        "".join(",".join(str(v) for v in r) + ",-1,-1,-1\n" for r in rows), encoding="utf-8"
    )
    return seq


# ----------------------------------------------------------------------------- seqinfo.ini


def test_read_sequence_info_values(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path, "vineyard-row-3", length=5, width=80, height=60, rate=14)
    info = read_sequence_info(seq)
    assert info.name == "vineyard-row-3"
    assert info.path == seq
    assert info.frame_rate == 14.0
    assert isinstance(info.frame_rate, float)
    assert info.length == 5
    assert (info.width, info.height) == (80, 60)
    assert info.im_dir == "img1"
    assert info.im_ext == ".jpg"


def test_frame_paths_name_existing_images(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path, length=3)
    paths = frame_paths(read_sequence_info(seq))
    assert [p.name for p in paths] == ["000001.jpg", "000002.jpg", "000003.jpg"]
    for p in paths:
        img = cv2.imread(str(p))
        assert img is not None
        assert img.shape == (48, 64, 3)


def test_name_defaults_to_folder_and_optional_keys_to_defaults(tmp_path: Path) -> None:
    seq = tmp_path / "from-folder"
    seq.mkdir()
    (seq / "seqinfo.ini").write_text(
        "[Sequence]\nframeRate=30\nseqLength=2\nimWidth=10\nimHeight=20\n", encoding="utf-8"
    )
    info = read_sequence_info(seq)
    assert info.name == "from-folder"
    assert (info.im_dir, info.im_ext) == ("img1", ".jpg")


def test_custom_image_folder_and_extension(tmp_path: Path) -> None:
    seq = tmp_path / "s"
    seq.mkdir()
    (seq / "seqinfo.ini").write_text(seqinfo("s", 25, 2, 8, 8, "frames", ".png"), encoding="utf-8")
    info = read_sequence_info(seq)
    assert frame_paths(info) == [seq / "frames" / "000001.png", seq / "frames" / "000002.png"]
    assert info.frame_rate == 25.0


MALFORMED_SEQINFO = {
    "no-section": "frameRate=30\nseqLength=2\nimWidth=10\nimHeight=20\n",
    "wrong-section": "[Seq]\nframeRate=30\nseqLength=2\nimWidth=10\nimHeight=20\n",
    "missing-frame-rate": "[Sequence]\nseqLength=2\nimWidth=10\nimHeight=20\n",
    "missing-length": "[Sequence]\nframeRate=30\nimWidth=10\nimHeight=20\n",
    "missing-height": "[Sequence]\nframeRate=30\nseqLength=2\nimWidth=10\n",
    "non-numeric-rate": "[Sequence]\nframeRate=fast\nseqLength=2\nimWidth=10\nimHeight=20\n",
    "fractional-length": "[Sequence]\nframeRate=30\nseqLength=2.5\nimWidth=10\nimHeight=20\n",
    "duplicate-key": "[Sequence]\nframeRate=30\nframeRate=25\nseqLength=2\nimWidth=10\nimHeight=20\n",
    "empty-file": "",
}


@pytest.mark.parametrize("name", [*MALFORMED_SEQINFO, "not-utf8"], ids=[*MALFORMED_SEQINFO, "not-utf8"])
def test_malformed_seqinfo_raises_sequence_error_naming_the_file(tmp_path: Path, name: str) -> None:
    seq = tmp_path / "bad"
    seq.mkdir()
    if name == "not-utf8":
        (seq / "seqinfo.ini").write_bytes(b"\xff\xfe[Sequence]\nframeRate=30\n")
    else:
        (seq / "seqinfo.ini").write_text(MALFORMED_SEQINFO[name], encoding="utf-8")
    with pytest.raises(SequenceError) as info:
        read_sequence_info(seq)
    assert "seqinfo.ini" in str(info.value)
    assert str(seq) in str(info.value)
    assert isinstance(info.value, AgrisortLogsError)


def test_missing_seqinfo_raises_sequence_error(tmp_path: Path) -> None:
    with pytest.raises(SequenceError, match=re.escape("seqinfo.ini")):
        read_sequence_info(tmp_path)


# ----------------------------------------------------------------------------- find_sequences


def test_find_sequences_on_a_sequence(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path)
    assert find_sequences([seq]) == [seq]


def test_find_sequences_on_a_folder_of_sequences(tmp_path: Path) -> None:
    names = ["row-b", "row-a", "row-c"]
    for n in names:
        make_sequence(tmp_path, n)
    (tmp_path / "not-a-sequence").mkdir()
    (tmp_path / "notes.txt").write_text("x", encoding="utf-8")
    found = find_sequences([tmp_path])
    assert found == [tmp_path / n for n in sorted(names)]


def test_find_sequences_mixes_both_kinds(tmp_path: Path) -> None:
    folder = tmp_path / "many"
    folder.mkdir()
    a, b = make_sequence(folder, "a"), make_sequence(folder, "b")
    single = make_sequence(tmp_path, "single")
    assert find_sequences([single, folder]) == [single, a, b]


@pytest.mark.parametrize("kind", ["empty-folder", "missing-path", "a-file"])
def test_find_sequences_rejects_what_is_neither(tmp_path: Path, kind: str) -> None:
    target = tmp_path / "x"
    if kind == "empty-folder":
        target.mkdir()
    elif kind == "a-file":
        target.write_text("hello", encoding="utf-8")
    with pytest.raises(SequenceError) as info:
        find_sequences([target])
    assert str(target) in str(info.value)


# ----------------------------------------------------------------------------- det.txt


def test_read_detections_converts_and_groups(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path)
    dets = read_detections(seq / "det" / "det.txt", length=4)
    frames = sorted({int(r[0]) for r in DETECTIONS})
    assert sorted(dets) == frames
    for f in frames:
        rows = [r for r in DETECTIONS if r[0] == f]
        got = dets[f]
        assert isinstance(got, FrameDetections)
        assert got.boxes.shape == (len(rows), 4)
        # within a frame, the file's order is kept
        expected = np.array([[x, y, x + w, y + h] for _, _, x, y, w, h, _ in rows])
        np.testing.assert_allclose(got.boxes, expected)
        np.testing.assert_allclose(got.scores, [r[6] for r in rows])
    # frames without detections are absent
    assert 4 not in dets


def test_read_detections_single_line_and_seven_columns(tmp_path: Path) -> None:
    path = tmp_path / "det.txt"
    path.write_text("2,-1,5,6,7,8,0.5\n", encoding="utf-8")
    dets = read_detections(path)
    assert list(dets) == [2]
    np.testing.assert_allclose(dets[2].boxes, [[5, 6, 12, 14]])
    np.testing.assert_allclose(dets[2].scores, [0.5])


def test_read_detections_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "det.txt"
    path.write_text("", encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
        assert read_detections(path) == {}


MALFORMED_DET = {
    "too-few-columns": "1,-1,5,6,7,8\n",
    "text-value": "1,-1,five,6,7,8,0.9,-1,-1,-1\n",
    "frame-zero": "0,-1,5,6,7,8,0.9,-1,-1,-1\n",
    "fractional-frame": "1.5,-1,5,6,7,8,0.9,-1,-1,-1\n",
    "beyond-length": "1,-1,5,6,7,8,0.9\n99,-1,5,6,7,8,0.9\n",
    "ragged-lines": "1,-1,5,6,7,8,0.9,-1,-1,-1\n2,-1,5,6\n",
}


@pytest.mark.parametrize("name", list(MALFORMED_DET), ids=list(MALFORMED_DET))
def test_malformed_det_raises_detection_file_error_naming_the_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / f"det-{name}.txt"
    path.write_text(MALFORMED_DET[name], encoding="utf-8")
    with pytest.raises(DetectionFileError) as info:
        read_detections(path, length=4)
    assert path.name in str(info.value)
    assert isinstance(info.value, AgrisortLogsError)


def test_missing_det_raises_detection_file_error(tmp_path: Path) -> None:
    path = tmp_path / "det" / "det.txt"
    with pytest.raises(DetectionFileError, match=re.escape("det.txt")):
        read_detections(path)


# ----------------------------------------------------------------------------- results


def test_write_then_read_results_round_trip_sorted(tmp_path: Path) -> None:
    rows = [
        (3, 2, 10.0, 20.0, 30.0, 40.0, 0.9),
        (1, 5, 1.25, 2.5, 10.0, 12.0, 0.8),
        (3, 1, 40.0, 10.0, 6.0, 7.0, 0.6),
        (1, 2, 100.0, 50.0, 20.0, 25.0, 0.35),
        (2, 7, 60.25, 30.75, 8.5, 9.25, 0.5555),
    ]
    path = tmp_path / "out" / "seqA.txt"
    write_results(path, rows)
    back = read_results(path)
    assert back.shape == (len(rows), 7)
    expected = np.array(sorted(rows, key=lambda r: (r[0], r[1])))
    np.testing.assert_allclose(back, expected, atol=5e-5)
    # MOT's ten columns: the three unused ones are -1
    first = path.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert len(first) == 10
    assert first[7:] == ["-1", "-1", "-1"]


def test_write_results_rounds_to_two_decimals(tmp_path: Path) -> None:
    path = tmp_path / "r.txt"
    write_results(path, [(1, 1, 1.23456, 2.0, 3.0, 4.0, 0.123456)])
    back = read_results(path)
    np.testing.assert_allclose(back[0, 2], 1.23)
    np.testing.assert_allclose(back[0, 6], 0.1235)


def test_write_results_leaves_no_temp_file(tmp_path: Path) -> None:
    path = tmp_path / "res" / "seq.txt"
    write_results(path, [(1, 1, 1.0, 2.0, 3.0, 4.0, 0.5)])
    write_results(path, [(2, 3, 1.0, 2.0, 3.0, 4.0, 0.5)])  # overwrite
    assert sorted(p.name for p in path.parent.iterdir()) == ["seq.txt"]
    back = read_results(path)
    assert back[:, :2].tolist() == [[2.0, 3.0]]


def test_write_results_with_no_rows(tmp_path: Path) -> None:
    path = tmp_path / "empty.txt"
    write_results(path, [])
    assert path.read_text(encoding="utf-8") == ""
    assert list(tmp_path.iterdir()) == [path]


def test_read_results_missing_file_raises_sequence_error(tmp_path: Path) -> None:
    path = tmp_path / "nope.txt"
    with pytest.raises(SequenceError, match=re.escape("nope.txt")):
        read_results(path)


@pytest.mark.parametrize(
    "text",
    ["1,2,3,4,5,6\n", "1,2,3,4,5,6,7\n1,2,3\n", "1,2,x,4,5,6,7,-1,-1,-1\n"],
    ids=["six-columns", "ragged", "text-value"],
)
def test_read_results_malformed_raises_sequence_error(tmp_path: Path, text: str) -> None:
    path = tmp_path / "broken-results.txt"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SequenceError, match=re.escape("broken-results.txt")):
        read_results(path)


def test_read_results_empty_file_gives_no_rows(tmp_path: Path) -> None:
    path = tmp_path / "empty.txt"
    write_results(path, [])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert read_results(path).shape == (0, 7)


def test_tracker_boxes_written_as_results_read_back(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path)
    dets = read_detections(seq / "det" / "det.txt")
    rows = []
    for frame, fd in dets.items():
        for k, (b, s) in enumerate(zip(fd.boxes, fd.scores, strict=True)):
            rows.append((frame, k + 1, b[0], b[1], b[2] - b[0], b[3] - b[1], float(s)))
    out = tmp_path / "res.txt"
    write_results(out, rows)
    back = read_results(out)
    # x, y, w, h written from the xyxy boxes give the det.txt values back
    originals = sorted((r[0], r[2], r[3], r[4], r[5]) for r in DETECTIONS)
    got = sorted(tuple(v) for v in back[:, [0, 2, 3, 4, 5]].tolist())
    np.testing.assert_allclose(np.array(got), np.array(originals), atol=5e-3)


def test_read_detections_drops_unusable_rows_with_one_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Rows with nan or inf, or a zero or negative width or height, are dropped; the rest are kept."""
    path = tmp_path / "det" / "det.txt"
    path.parent.mkdir()
    lines = [
        "1,-1,10,20,30,40,0.9,-1,-1,-1",
        "1,-1,nan,20,30,40,0.8,-1,-1,-1",  # line 2
        "2,-1,10,20,30,40,0.7,-1,-1,-1",
        "2,-1,10,20,0,40,0.7,-1,-1,-1",  # line 4: zero width
        "3,-1,10,20,30,-5,0.7,-1,-1,-1",  # line 5: negative height
        "3,-1,10,20,30,40,inf,-1,-1,-1",  # line 6: infinite score
        "",
        "3,-1,1,2,3,4,0.5,-1,-1,-1",
        "nan,-1,1,2,3,4,0.5,-1,-1,-1",  # line 9: nan frame
        "4,-1,1,2,3,4,0.5,-1,-1,-1",
        "4,-1,1,2,3,-inf,0.5,-1,-1,-1",  # line 11
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING):
        dets = read_detections(path, length=4)
    assert sorted(dets) == [1, 2, 3, 4]
    np.testing.assert_allclose(dets[1].boxes, [[10, 20, 40, 60]])
    np.testing.assert_allclose(dets[2].scores, [0.7])
    np.testing.assert_allclose(dets[3].boxes, [[1, 2, 4, 6]])
    np.testing.assert_allclose(dets[4].boxes, [[1, 2, 4, 6]])
    warnings_ = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings_) == 1
    assert warnings_[0].startswith(f"{path}: 6 of 10 detections dropped")
    assert "lines 2, 4, 5, 6, 9, ..." in warnings_[0]


def test_read_detections_clean_file_warns_nothing(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "det.txt"
    path.write_text("2,-1,5,6,7,8,0.5\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING):
        read_detections(path)
    assert not caplog.records
