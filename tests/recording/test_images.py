"""Image messages: classification, raw and compressed decoding, Foxglove encodings, reduced JPEG decode."""

from __future__ import annotations

import base64
import struct
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from agrisort_logs.errors import EncodingError, FrameError
from agrisort_logs.pipeline.demo import DemoSpec, render_demo
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording.imagedecode import compressed_size, decode_image, jpeg_size, reduction_for
from agrisort_logs.recording.images import COLOR, DEPTH, GREY, ImageMessage, image_kind, image_message
from converters.recording import sequence_to_recording

RNG = np.random.default_rng(3)
BGR = RNG.integers(0, 255, (48, 64, 3), dtype=np.uint8)


def _jpeg(img: np.ndarray, quality: int = 95) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize(
    ("encoding", "compressed", "kind"),
    [
        ("rgb8", False, COLOR),
        ("bgr8", False, COLOR),
        ("bgra8", False, COLOR),
        ("bayer_rggb8", False, COLOR),
        ("mono8", False, GREY),
        ("mono16", False, GREY),
        ("16UC1", False, DEPTH),
        ("32FC1", False, DEPTH),
        ("jpeg", True, COLOR),
        ("png", True, COLOR),
        ("rgb8; jpeg compressed bgr8", True, COLOR),
        ("16UC1; compressedDepth png", True, DEPTH),
        ("mono8; jpeg compressed mono8", True, GREY),
        ("h264", True, None),
        ("xyz123", False, None),
    ],
    ids=lambda v: str(v),
)
def test_image_kind(encoding: str, compressed: bool, kind: str | None) -> None:
    assert image_kind(encoding, compressed) == kind


def _raw(img: np.ndarray, encoding: str, pad: int = 0) -> ImageMessage:
    h, w = img.shape[:2]
    row = img.reshape(h, -1).view(np.uint8)
    step = row.shape[1] + pad
    buf = np.zeros((h, step), np.uint8)
    buf[:, : row.shape[1]] = row
    return ImageMessage(False, encoding, buf.tobytes(), w, h, step)


@pytest.mark.parametrize("pad", [0, 7, 64], ids=lambda p: f"pad{p}")
@pytest.mark.parametrize(
    ("encoding", "make", "want_bgr"),
    [
        ("bgr8", lambda: BGR, lambda: BGR),
        ("rgb8", lambda: BGR[:, :, ::-1].copy(), lambda: BGR),
        ("rgba8", lambda: np.dstack([BGR[:, :, ::-1], np.full(BGR.shape[:2], 255, np.uint8)]), lambda: BGR),
        ("mono8", lambda: BGR[:, :, 0].copy(), lambda: BGR[:, :, 0]),
    ],
    ids=["bgr8", "rgb8", "rgba8", "mono8"],
)
def test_raw_decode_honours_step(encoding: str, make, want_bgr, pad: int) -> None:  # type: ignore[no-untyped-def]
    frame = decode_image(_raw(make(), encoding, pad), grey=False)
    assert (frame.width, frame.height) == (64, 48)
    assert np.array_equal(frame.image, want_bgr())


def test_raw_mono16_big_endian() -> None:
    px = (np.arange(48 * 64, dtype=np.uint16).reshape(48, 64) * 13) % 65535
    msg = ImageMessage(False, "mono16", px.astype(">u2").tobytes(), 64, 48, 128, bigendian=True)
    out = decode_image(msg, grey=True).image
    assert np.array_equal(out, (px >> 8).astype(np.uint8))


@pytest.mark.parametrize(
    ("msg", "error"),
    [
        (ImageMessage(False, "rgb8", b"\0" * 100, 64, 48, 192), FrameError),  # too little data
        (ImageMessage(False, "rgb8", b"\0" * 9216, 64, 48, 100), FrameError),  # step shorter than a row
        (ImageMessage(False, "16UC1", b"\0" * 6144, 64, 48, 128), EncodingError),  # depth
        (ImageMessage(False, "nv12", b"\0" * 6144, 64, 48, 64), EncodingError),  # unknown
        (ImageMessage(True, "jpeg", b"not a jpeg at all"), FrameError),
        (ImageMessage(True, "jpeg", _jpeg(BGR)[:400]), FrameError),  # cut short
        (ImageMessage(True, "h264", b"\0\0\0\1"), EncodingError),
    ],
    ids=["short-data", "short-step", "depth", "unknown-raw", "garbage-jpeg", "cut-jpeg", "h264"],
)
def test_bad_images_raise_our_errors(msg: ImageMessage, error: type[Exception]) -> None:
    with pytest.raises(error):
        decode_image(msg)


def test_jpeg_png_sizes_and_decode() -> None:
    jpg, png = _jpeg(BGR), _png(BGR)
    assert jpeg_size(jpg) == (64, 48) and compressed_size(png) == (64, 48) and jpeg_size(png) is None
    out = decode_image(ImageMessage(True, "png", png), grey=False)
    assert np.array_equal(out.image, BGR)
    out = decode_image(ImageMessage(True, "rgb8; jpeg compressed bgr8", jpg), grey=False)
    assert out.image.shape == BGR.shape


@pytest.mark.parametrize("reduce", [1, 2, 4, 8])
def test_reduced_jpeg_keeps_full_size(reduce: int) -> None:
    big = cv2.resize(BGR, (1280, 720), interpolation=cv2.INTER_LINEAR)
    out = decode_image(ImageMessage(True, "jpeg", _jpeg(big)), grey=True, reduce=reduce)
    assert (out.width, out.height) == (1280, 720)
    assert out.image.shape == (720 // reduce, 1280 // reduce)
    ref = cv2.resize(
        cv2.cvtColor(big, cv2.COLOR_BGR2GRAY), (1280 // reduce, 720 // reduce), interpolation=cv2.INTER_AREA
    )
    assert np.abs(out.image.astype(int) - ref.astype(int)).mean() < 6


@pytest.mark.parametrize(
    ("width", "work", "want"),
    [(1280, 640, 2), (1920, 640, 2), (2560, 640, 4), (640, 640, 1), (5200, 640, 8), (1280, 0, 1)],
)
def test_reduction_for(width: int, work: int, want: int) -> None:
    assert reduction_for(width, work) == want


def _pb_varint(v: int) -> bytes:
    out = b""
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out += bytes([b | 0x80])
        else:
            return out + bytes([b])


def _pb_field(num: int, wire: int, payload: bytes | int) -> bytes:
    key = _pb_varint(num << 3 | wire)
    if wire == 0:
        assert isinstance(payload, int)
        return key + _pb_varint(payload)
    if wire == 5:
        assert isinstance(payload, int)
        return key + struct.pack("<I", payload)
    assert isinstance(payload, bytes)
    return key + _pb_varint(len(payload)) + payload


def test_foxglove_compressed_image_protobuf_json_and_cdr_objects() -> None:
    jpg = _jpeg(BGR)
    stamp = _pb_field(1, 0, 1700000000) + _pb_field(2, 0, 250)
    pb = _pb_field(1, 2, stamp) + _pb_field(4, 2, b"cam") + _pb_field(2, 2, jpg) + _pb_field(3, 2, b"jpeg")
    got = image_message("foxglove.CompressedImage", pb, encoding="protobuf")
    assert got.compressed and got.encoding == "jpeg" and got.data == jpg and got.frame_id == "cam"
    assert got.stamp_ns == 1700000000 * 10**9 + 250
    js = {
        "timestamp": {"sec": 5, "nsec": 6},
        "frame_id": "c",
        "data": base64.b64encode(jpg).decode(),
        "format": "jpeg",
    }
    got = image_message("foxglove.CompressedImage", js, encoding="json")
    assert got.data == jpg and got.stamp_ns == 5 * 10**9 + 6
    obj = SimpleNamespace(
        timestamp=SimpleNamespace(sec=7, nanosec=8),
        frame_id="f",
        data=np.frombuffer(jpg, np.uint8),
        format="jpeg",
    )
    got = image_message("foxglove_msgs/msg/CompressedImage", obj)
    assert got.stamp_ns == 7 * 10**9 + 8 and decode_image(got, grey=False).image.shape == BGR.shape


def test_foxglove_raw_image_protobuf() -> None:
    raw = BGR.tobytes()
    stamp = _pb_field(1, 0, 3)
    pb = (
        _pb_field(1, 2, stamp)
        + _pb_field(7, 2, b"cam")
        + _pb_field(2, 5, 64)
        + _pb_field(3, 5, 48)
        + _pb_field(4, 2, b"bgr8")
        + _pb_field(5, 5, 64 * 3)
        + _pb_field(6, 2, raw)
    )
    got = image_message("foxglove.RawImage", pb, encoding="protobuf")
    assert (got.width, got.height, got.step, got.encoding) == (64, 48, 192, "bgr8")
    assert np.array_equal(decode_image(got, grey=False).image, BGR)


def test_malformed_protobuf_is_a_frame_error() -> None:
    with pytest.raises(FrameError):
        image_message("foxglove.CompressedImage", b"\x0a\xff\xff\xff\xff\x0f", encoding="protobuf")
    with pytest.raises(EncodingError):
        image_message("std_msgs/msg/String", SimpleNamespace(data="x"))


def test_fast_decode_tracks_like_a_full_decode(tmp_path: Path) -> None:
    """Decoding JPEGs at a reduced scale gives the tracks a full decode (resized by the estimator) gives."""
    seq = render_demo(tmp_path / "seq", DemoSpec(frames=60, width=1280, height=720, bunches=14))
    rec = sequence_to_recording(seq, tmp_path / "row.mcap").path
    tables = []
    for fast in (True, False):
        s = process_recording(rec, tmp_path / f"out{fast}", ProcessOptions(fast_decode=fast))
        tables.append(pq.read_table(s.outputs["tracks"]).to_pydict())
        assert s.cameras[0].frames_decoded == 60 and s.cameras[0].width == 1280
    fast, full = tables
    assert set(fast["track_id"]) == set(full["track_id"])
    def key(t: dict[str, list[float]]) -> dict[tuple[float, float], tuple[float, ...]]:
        cols = (t["frame_index"], t["track_id"], t["x"], t["y"], t["w"], t["h"])
        return {(f, i): (x, y, w, h) for f, i, x, y, w, h in zip(*cols, strict=True)}

    a, b = key(fast), key(full)
    common = a.keys() & b.keys()
    assert len(common) >= 0.97 * max(len(a), len(b))
    err = np.array([np.abs(np.subtract(a[k], b[k])).max() for k in common])
    assert np.median(err) < 0.05 and np.percentile(err, 95) < 0.5  # measured: 6e-5 and 0.004 px
