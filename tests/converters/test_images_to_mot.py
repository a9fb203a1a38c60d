from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from agrisort_logs.mot import frame_paths, read_detections, read_sequence_info
from converters import ConversionError, images_to_mot


def _images(folder: Path, n: int, ext: str = ".png") -> None:
    folder.mkdir()
    rng = np.random.default_rng(0)
    for k in range(n):
        cv2.imwrite(str(folder / f"frame_{k:03d}{ext}"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))


@pytest.mark.parametrize("link", [True, False], ids=["symlink", "copy"])
def test_images_to_mot_round_trip(tmp_path: Path, link: bool) -> None:
    _images(tmp_path / "cam", 5)
    det = tmp_path / "det.txt"
    det.write_text("2,-1,1,2,10,12,0.9,-1,-1,-1\n")
    seq = images_to_mot(tmp_path / "cam", tmp_path / "out", 10, detections=det, link=link)
    info = read_sequence_info(seq)
    assert (info.length, info.width, info.height, info.frame_rate, info.im_ext) == (5, 64, 48, 10.0, ".png")
    paths = frame_paths(info)
    originals = sorted((tmp_path / "cam").iterdir())
    for p, o in zip(paths, originals, strict=True):
        assert p.read_bytes() == o.read_bytes()
        assert p.is_symlink() == link
    assert read_detections(seq / "det" / "det.txt", info.length)[2].boxes.tolist() == [[1, 2, 11, 14]]


@pytest.mark.parametrize(
    ("setup", "message"),
    [("empty", "no .jpg"), ("mixed", "mixed image types"), ("corrupt", "cannot decode")],
    ids=["no-images", "mixed-types", "corrupt-first-image"],
)
def test_images_to_mot_errors(tmp_path: Path, setup: str, message: str) -> None:
    src = tmp_path / "cam"
    if setup == "empty":
        src.mkdir()
    elif setup == "mixed":
        _images(src, 2)
        cv2.imwrite(str(src / "z.jpg"), np.zeros((4, 4, 3), np.uint8))
    else:
        src.mkdir()
        (src / "a.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ConversionError, match=message):
        images_to_mot(src, tmp_path / "out", 30)
