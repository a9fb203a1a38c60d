"""converters.video: H.264 in MP4 (yuv420p, moov first), read back with PyAV."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from videoprobe import probe, top_atoms

from converters.errors import VideoError
from converters.video import VideoWriter


def _frames(n: int, width: int, height: int) -> list[np.ndarray]:
    out = []
    for k in range(n):
        img = np.zeros((height, width, 3), np.uint8)
        img[:, : width // 2] = (40, 120, 220)
        img[:, width // 2 :] = (200, 60, 10 + 10 * k)
        out.append(img)
    return out


@pytest.mark.parametrize("suffix", [".mp4", ".m4v", ".mov"])
def test_h264_yuv420p_with_the_index_first(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"v{suffix}"
    frames = _frames(12, 96, 64)
    writer = VideoWriter(path, 15.0, (96, 64))
    for img in frames:
        writer.write(img)
    writer.close()
    got = probe(path)
    assert (got.codec, got.tag, got.pix_fmt) == ("h264", "avc1", "yuv420p")
    assert (got.width, got.height, len(got.frames)) == (96, 64, 12)
    atoms = top_atoms(path)
    assert atoms.index("moov") < atoms.index("mdat"), atoms
    for want, img in zip(frames, got.frames, strict=True):  # lossy, but the colours stay
        assert np.abs(img[8:-8, 8:40].astype(int) - want[8:-8, 8:40]).max() <= 12
        assert np.abs(img[8:-8, 56:88].astype(int) - want[8:-8, 56:88]).max() <= 12


def test_odd_sizes_are_padded_to_even(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, 10.0, (65, 49)) as writer:
        for img in _frames(3, 65, 49):
            writer.write(img)
    got = probe(path)
    assert (got.codec, got.pix_fmt, got.width, got.height, len(got.frames)) == ("h264", "yuv420p", 66, 50, 3)


def test_mkv_holds_h264_and_webm_vp9(tmp_path: Path) -> None:
    for name, codec in (("v.mkv", "h264"), ("v.webm", "vp9")):
        with VideoWriter(tmp_path / name, 15.0, (32, 32)) as writer:
            for img in _frames(4, 32, 32):
                writer.write(img)
        got = probe(tmp_path / name)
        assert (got.codec, got.pix_fmt, len(got.frames)) == (codec, "yuv420p", 4)


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(VideoError, match=r"v\.gif: give the video a \.mp4 name"):
        VideoWriter(tmp_path / "v.gif", 15.0, (32, 32))
    with pytest.raises(VideoError, match=r"no-such-folder.*v\.mp4: cannot write a video here"):
        VideoWriter(tmp_path / "no-such-folder" / "v.mp4", 15.0, (32, 32))
    writer = VideoWriter(tmp_path / "v.mp4", 15.0, (32, 32))
    with pytest.raises(VideoError, match=r"v\.mp4: frame 0 is 16x32, not 32x32"):
        writer.write(np.zeros((32, 16, 3), np.uint8))
    writer.abandon()
