"""``process`` on a recording of 1x1 PNG frames, one of them with a bad CRC (the issue's recording).

It died with ``cv2.error (-215) inv_scale_x > 0`` in the ORB retry; now each frame is judged by its own
decode (the corrupt one skipped for its libpng error, the two good ones decoded) and camera motion on a
one-pixel frame is a failed estimate, whatever the estimator.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from corrupt_images import bad_png_crc, png
from recordings import (
    COMPRESSED,
    DETECTIONS_TYPE,
    McapTopic,
    compressed_image_cdr,
    detections_cdr,
    write_mcap,
)

from agrisort_logs.cli import main
from agrisort_logs.rosmsgs import make_typestore

START = 1_000_000_000


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    store = make_typestore(2)
    frames = [png(1, 1, 0), bad_png_crc(png(1, 1, 1)), png(1, 1, 2)]
    stamps = [START + k * 100_000_000 for k in range(len(frames))]
    none = np.zeros((0, 4))
    msgs = [(1, t, detections_cdr(store, t, none, np.zeros(0))) for t in stamps]
    msgs += [(0, t, compressed_image_cdr(store, t, f, "png")) for t, f in zip(stamps, frames, strict=True)]
    topics = [McapTopic("/cam/image/compressed", COMPRESSED), McapTopic("/cam/detections", DETECTIONS_TYPE)]
    return write_mcap(tmp_path_factory.mktemp("tiny") / "tiny.mcap", topics, sorted(msgs, key=lambda m: m[1]))


@pytest.mark.parametrize("cmc", ["lk-affine", "orb-affine", "orb-homography"])
def test_process_on_1x1_png_frames(tiny: Path, tmp_path: Path, cmc: str) -> None:
    args = ["process", str(tiny), "--out", str(tmp_path), "--cmc", cmc]  # decoded on a worker thread
    assert main([*args, "--no-progress"]) == 0
    cam = json.loads((tmp_path / "tiny" / "summary.json").read_text())["cameras"][0]
    assert (cam["frames_read"], cam["frames_decoded"], cam["frames_skipped"]) == (3, 2, 1)
    assert [s["frame_index"] for s in cam["skipped"]] == [1]
    assert cam["skipped"][0]["reason"] == "the image data is corrupt (libpng error: IDAT: CRC error)"
