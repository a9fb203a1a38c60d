"""A frame is judged corrupt by its own decode alone, never by what was written to stderr meanwhile.

Decoding captures file descriptor 2 (libjpeg and libpng complain there). While a worker thread decodes,
the main thread logs, as ``process`` does, that an earlier frame was skipped, quoting the decoder's
complaint ("... corrupt (libpng error: IDAT: CRC error)"); that line landed in the capture and made the
good frame being decoded "corrupt" too, its reason the quoted one with one more bracket. Here corrupt and
valid JPEG and PNG frames (1x1 PNGs among them) are decoded on worker threads, in order, many times,
with the skips logged to stderr: every run must skip exactly the corrupt frames, each for its own reason.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np
import pytest
from corrupt_images import bad_png_crc, png

from agrisort_logs.errors import FrameError
from agrisort_logs.pipeline.workers import decode_for_tracking
from agrisort_logs.recording.images import DecodedFrame, ImageMessage
from agrisort_logs.stderr import LockedStderrHandler

RUNS = 25


def _jpeg(seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (7, 7), 0)
    return bytes(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1])


def _bad_jpeg(data: bytes) -> bytes:
    """The JPEG with bytes of its scan data replaced by a marker: libjpeg warns ``Corrupt JPEG data``."""
    b = bytearray(data)
    mid = len(b) // 2
    b[mid : mid + 2] = b"\xff\xd0"  # a restart marker where none belongs
    return bytes(b)


def _frames() -> list[tuple[bytes, bool]]:
    """(data, corrupt) in the order of a recording: PNG 1x1, larger PNG and JPEG frames, some corrupt."""
    frames = []
    for k in range(6):
        frames += [
            (png(1, 1, k), False),
            (bad_png_crc(png(1, 1, 100 + k)), True),
            (png(1, 1, 200 + k), False),
            (_jpeg(k), False),
            (_bad_jpeg(_jpeg(300 + k)), True),
            (png(48, 64, k), False),
            (bad_png_crc(png(48, 64, 400 + k)), True),
            (_jpeg(500 + k), False),
        ]
    return frames


def _decode(data: bytes) -> tuple[DecodedFrame | None, str]:
    fmt = "png" if data[:4] == b"\x89PNG" else "jpeg"
    try:
        return decode_for_tracking(ImageMessage(True, fmt, data), 320), ""
    except FrameError as err:
        return None, str(err)


@pytest.fixture
def stderr_log() -> Iterator[logging.Logger]:
    """A logger writing to the real stderr (file descriptor 2) with the command line's handler."""
    log = logging.getLogger("agrisort-test-decode-threads")
    handler = LockedStderrHandler(sys.__stderr__)
    log.addHandler(handler)
    log.propagate = False
    yield log
    log.removeHandler(handler)


def test_the_same_frames_are_skipped_every_run(stderr_log: logging.Logger) -> None:
    frames = _frames()
    corrupt = [i for i, (_d, bad) in enumerate(frames) if bad]
    with ThreadPoolExecutor(max_workers=2) as pool:
        for run in range(RUNS):
            futures: list[Future[tuple[DecodedFrame | None, str]]] = [
                pool.submit(_decode, d) for d, _ in frames
            ]
            skipped, reasons = [], {}
            for i, fut in enumerate(futures):
                image, why = fut.result()
                if image is None:
                    skipped.append(i)
                    reasons[i] = why
                    stderr_log.warning("rec.mcap: /camera frame %d skipped: %s", i, why)
            assert skipped == corrupt, f"run {run}: skipped {skipped}: {[reasons[i] for i in skipped]}"
            for i in skipped:
                assert reasons[i].count("(") == reasons[i].count(")") == 1, reasons[i]
                assert ("libpng error" in reasons[i]) == (frames[i][0][:4] == b"\x89PNG"), reasons[i]
