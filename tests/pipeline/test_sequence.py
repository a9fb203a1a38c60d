"""agrisort_logs.pipeline.sequence (``track``'s run): image files that cannot be used are skipped, counted
and named, and libjpeg's and OpenCV's own lines stay off the terminal."""

from __future__ import annotations

import logging
import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from agrisort_logs.errors import FrameError
from agrisort_logs.mot import frame_paths, read_results, read_sequence_info
from agrisort_logs.pipeline.sequence import read_frame, track_sequence
from tracker import TrackerConfig

DECODER_LINES = ("Corrupt JPEG", "Premature end", "JPEG", "[ WARN", "[ERROR", "libpng")


def _zeroed_middle(jpg: bytes) -> bytes:
    mid = len(jpg) // 2
    return jpg[:mid] + bytes(3000) + jpg[mid + 3000 :]


def _flipped(jpg: bytes) -> bytes:
    sos = jpg.index(b"\xff\xda")
    start = sos + 2 + struct.unpack_from(">H", jpg, sos + 2)[0]
    data = bytearray(jpg)
    third = (len(jpg) - start) // 3
    for k in range(start + third, len(jpg) - third, 97):
        data[k] ^= 0x5A
    return bytes(data)


DAMAGE = {
    10: ("zeroed-middle", _zeroed_middle),
    20: ("cut-60", lambda jpg: jpg[: len(jpg) * 6 // 10]),
    30: ("flipped", _flipped),
    40: ("cut-60-eoi", lambda jpg: jpg[: len(jpg) * 6 // 10] + b"\xff\xd9"),
}


@pytest.fixture
def damaged(demo_seq: Path, tmp_path: Path) -> tuple[Path, dict[int, Path]]:
    """A copy of the demo row with frames 10, 20, 30 and 40 damaged and frame 50 missing."""
    seq = tmp_path / "DemoRow"
    shutil.copytree(demo_seq, seq)
    paths = {}
    for k, (_, damage) in DAMAGE.items():
        p = seq / "img1" / f"{k:06d}.jpg"
        p.write_bytes(damage(p.read_bytes()))
        paths[k] = p
    paths[50] = seq / "img1" / "000050.jpg"
    paths[50].unlink()
    return seq, paths


@pytest.mark.slow
def test_damaged_frames_are_skipped_counted_and_named_with_nothing_from_the_decoder(
    damaged: tuple[Path, dict[int, Path]],
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    seq, bad = damaged
    before = {p.name: p.read_bytes() for p in (seq / "img1").iterdir()}
    with caplog.at_level(logging.WARNING):
        run = track_sequence(read_sequence_info(seq), tmp_path / "out", TrackerConfig())
    assert run.frames == 60
    assert run.skipped_frames == [str(bad[k]) for k in sorted(bad)]
    warned = [r.getMessage() for r in caplog.records]
    for k, p in bad.items():
        assert [w for w in warned if w.startswith(f"{p}: ") and "tracking this frame without it" in w], k
    err = capfd.readouterr().err
    assert not [line for line in err.splitlines() if any(m in line for m in DECODER_LINES)], err
    frames = set(np.unique(read_results(tmp_path / "out" / "DemoRow.txt")[:, 0]).astype(int))
    assert frames >= {9, 10, 11, 20, 30, 40, 50}  # the skipped frames still have (coasting) tracks
    assert {p.name: p.read_bytes() for p in (seq / "img1").iterdir()} == before  # input untouched


@pytest.mark.parametrize("k", sorted(DAMAGE), ids=[DAMAGE[k][0] for k in sorted(DAMAGE)])
def test_read_frame_rejects_damage(damaged: tuple[Path, dict[int, Path]], k: int) -> None:
    _, bad = damaged
    with pytest.raises(FrameError, match=r"cut short|corrupt"):
        read_frame(bad[k])


def test_read_frame_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(FrameError, match="cannot read the file"):
        read_frame(tmp_path / "000001.jpg")
    (tmp_path / "000002.jpg").write_bytes(b"")
    with pytest.raises(FrameError, match="empty"):
        read_frame(tmp_path / "000002.jpg")


def test_read_frame_gives_what_imread_gives(demo_seq: Path, tmp_path: Path) -> None:
    paths = frame_paths(read_sequence_info(demo_seq))
    img = cv2.imread(str(paths[0]), cv2.IMREAD_COLOR)
    assert img is not None
    png = tmp_path / "000001.png"
    cv2.imwrite(str(png), img)
    for p in [*paths, png]:
        want = cv2.imread(str(p), cv2.IMREAD_COLOR)
        assert want is not None
        assert np.array_equal(read_frame(p), want), p


@pytest.mark.slow
def test_track_sequence_stitches_offline_with_the_default_preset(demo_seq: Path, tmp_path: Path) -> None:
    from agrisort_logs.mot import read_results, read_sequence_info
    from agrisort_logs.pipeline.sequence import track_sequence
    from tracker import TrackerConfig

    info = read_sequence_info(demo_seq)
    run = track_sequence(info, tmp_path / "default", TrackerConfig.preset("default"))
    rows = read_results(tmp_path / "default" / f"{info.name}.txt")
    keys = [(int(f), int(i)) for f, i in rows[:, :2]]
    assert len(keys) == len(set(keys))  # one box per id and frame
    assert len(set(rows[:, 1].astype(int))) == run.tracks <= run.tracks_before_stitching
    assert run.tracks_before_stitching - run.tracks == len(run.merges)
    merged = {m.merged for m in run.merges}
    assert not merged & set(rows[:, 1].astype(int))  # merged ids are gone from the results
    paper = track_sequence(info, tmp_path / "paper", TrackerConfig.preset("paper"))
    assert paper.merges == [] and paper.tracks == paper.tracks_before_stitching  # a purely causal run
