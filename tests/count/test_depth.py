"""Depth decoding, box distance and size, and the depth frame buffer (agrisort_logs.count.depth)."""

from __future__ import annotations

import base64
import math
import struct
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.count.depth import (
    DepthBuffer,
    Intrinsics,
    box_depth_m,
    box_size_cm,
    decode_depth,
    decode_rvl,
)
from agrisort_logs.count.errors import CameraInfoError, DepthEncodingError, DepthFrameError
from agrisort_logs.errors import EncodingError, FrameError
from agrisort_logs.recording.images import ImageMessage, image_message

RAW = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"
STAMP = 1_726_135_200_123_456_789


@pytest.fixture(scope="module", params=[1, 2], ids=["ros1", "ros2"])
def store(request: pytest.FixtureRequest) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if request.param == 1 else Stores.ROS2_HUMBLE)


def _ros1(store: Typestore) -> bool:
    return "seq" in store.types["std_msgs/msg/Header"].__dataclass_fields__


def _header(store: Typestore) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](sec=STAMP // 10**9, nanosec=STAMP % 10**9)
    if _ros1(store):
        return store.types["std_msgs/msg/Header"](seq=7, stamp=t, frame_id="depth")
    return store.types["std_msgs/msg/Header"](stamp=t, frame_id="depth")


def _round_trip(store: Typestore, msg: Any, typename: str) -> Any:
    """Serialise and deserialise, as a message read back from a bag."""
    if _ros1(store):
        return store.deserialize_ros1(bytes(store.serialize_ros1(msg, typename)), typename)
    return store.deserialize_cdr(bytes(store.serialize_cdr(msg, typename)), typename)


def _raw(store: Typestore, data: bytes, w: int, h: int, enc: str, step: int, big: bool = False) -> Any:
    msg = store.types[RAW](
        header=_header(store),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=int(big),
        step=step,
        data=np.frombuffer(data, np.uint8),
    )
    return _round_trip(store, msg, RAW)


def _compressed(store: Typestore, fmt: str, data: bytes) -> Any:
    msg = store.types[COMPRESSED](header=_header(store), format=fmt, data=np.frombuffer(data, np.uint8))
    return _round_trip(store, msg, COMPRESSED)


def _decode(msgtype: str, msg: Any) -> np.ndarray:
    img = image_message(msgtype, msg)
    assert img.stamp_ns == STAMP
    return decode_depth(img)


# --- encoders as compressed_depth_image_transport's codec.cpp writes the data -------------------------


def _png(values: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", values.astype(np.uint16))
    assert ok
    return bytes(buf.tobytes())


def _quantise(
    depth: np.ndarray, depth_max: float = 10.0, z0: float = 100.0
) -> tuple[np.ndarray, float, float]:
    """encodeCompressedDepthImage's inverse-depth quantisation of 32FC1 (float arithmetic, truncation)."""
    a = np.float32(z0 * (z0 + 1.0))
    b = np.float32(1.0 - a / np.float32(depth_max))
    d = depth.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = a / d + b
    keep = d < np.float32(depth_max)  # False for NaN too
    return np.where(keep, q, 0).astype(np.uint16), float(a), float(b)


def _rvl_compress(values: np.ndarray) -> bytes:
    """A direct port of RvlCodec::CompressRVL (image_transport_plugins' rvl_codec.cpp)."""
    words: list[int] = []
    state = {"word": 0, "n": 0}

    def vle(value: int) -> None:
        while True:
            nibble = value & 7
            value >>= 3
            if value:
                nibble |= 8
            state["word"] = ((state["word"] << 4) | nibble) & 0xFFFFFFFF
            state["n"] += 1
            if state["n"] == 8:
                words.append(state["word"])
                state["word"], state["n"] = 0, 0
            if not value:
                return

    px = [int(v) for v in values.reshape(-1)]
    i, previous = 0, 0
    while i < len(px):
        zeros = 0
        while i < len(px) and px[i] == 0:
            zeros, i = zeros + 1, i + 1
        vle(zeros)
        nonzeros = 0
        while i + nonzeros < len(px) and px[i + nonzeros]:
            nonzeros += 1
        vle(nonzeros)
        for _ in range(nonzeros):
            delta = px[i] - previous
            vle(((delta << 1) ^ (delta >> 31)) & 0xFFFFFFFF)
            previous = px[i]
            i += 1
    if state["n"]:
        words.append((state["word"] << 4 * (8 - state["n"])) & 0xFFFFFFFF)
    return struct.pack(f"<{len(words)}I", *words)


def _depth_header(a: float = 0.0, b: float = 0.0) -> bytes:
    return struct.pack("<iff", 0, a, b)  # ConfigHeader: format INV_DEPTH, depthParam[2]


def _rvl_payload(values: np.ndarray) -> bytes:
    h, w = values.shape
    return struct.pack("<II", w, h) + _rvl_compress(values)


MM = np.array([[0, 800, 1500, 65535], [1, 0, 1234, 2000], [999, 1000, 0, 4]], np.uint16)
MM_M = np.where(MM == 0, np.nan, MM.astype(np.float32) / 1000).astype(np.float32)
METRES = np.array([[0.8, 1.5, np.nan, 0.0], [np.inf, -1.0, 2.25, 9.5], [0.3, 0.31, 3.0, 12.0]], np.float32)


# --- raw images ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("big", [False, True], ids=["little", "big"])
@pytest.mark.parametrize("pad", [0, 6], ids=["packed", "padded"])
def test_raw_16uc1_millimetres_with_step_and_byte_order(store: Typestore, big: bool, pad: int) -> None:
    h, w = MM.shape
    rows = MM.astype(">u2" if big else "<u2").tobytes()
    data = b"".join(rows[r * w * 2 : (r + 1) * w * 2] + b"\xee" * pad for r in range(h))
    out = _decode(RAW, _raw(store, data, w, h, "16UC1", w * 2 + pad, big))
    assert out.dtype == np.float32 and out.shape == (h, w)
    np.testing.assert_allclose(out, MM_M, rtol=1e-6, equal_nan=True)
    assert np.isnan(out[0, 0]) and np.isnan(out[1, 1]) and out[0, 3] == pytest.approx(65.535)


@pytest.mark.parametrize("big", [False, True], ids=["little", "big"])
def test_raw_32fc1_metres_nan_zero_inf_negative_invalid(store: Typestore, big: bool) -> None:
    h, w = METRES.shape
    data = METRES.astype(">f4" if big else "<f4").tobytes() + b"\x00" * 4  # extra bytes at the end are fine
    out = _decode(RAW, _raw(store, data, w, h, "32FC1", w * 4, big))
    expect = METRES.copy()
    expect[~(np.isfinite(expect) & (expect > 0))] = np.nan
    np.testing.assert_array_equal(out, expect)
    assert int(np.isnan(out).sum()) == 4


def test_raw_decode_copies_so_the_message_buffer_can_go() -> None:
    buf = bytearray(MM.astype("<u2").tobytes())
    arr = np.frombuffer(buf, np.uint8)
    out = decode_depth(ImageMessage(False, "16UC1", arr, MM.shape[1], MM.shape[0], MM.shape[1] * 2))
    buf[:] = b"\x00" * len(buf)
    np.testing.assert_allclose(out, MM_M, rtol=1e-6, equal_nan=True)


def test_raw_depth_from_json_message() -> None:
    msg = {
        "header": {"stamp": {"sec": STAMP // 10**9, "nanosec": STAMP % 10**9}},
        "encoding": "16UC1",
        "width": MM.shape[1],
        "height": MM.shape[0],
        "step": MM.shape[1] * 2,
        "data": base64.b64encode(MM.astype("<u2").tobytes()).decode(),
    }
    out = decode_depth(image_message(RAW, msg, encoding="json"))
    np.testing.assert_allclose(out, MM_M, rtol=1e-6, equal_nan=True)


# --- compressed images ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fmt",
    ["16UC1; compressedDepth png", "16UC1; compressedDepth", "16uc1; compressedDepth png"],
    ids=["png", "old-no-method", "lower-case"],
)
def test_compressed_depth_16uc1_png(store: Typestore, fmt: str) -> None:
    out = _decode(COMPRESSED, _compressed(store, fmt, _depth_header() + _png(MM)))
    np.testing.assert_allclose(out, MM_M, rtol=1e-6, equal_nan=True)


def test_compressed_image_transport_16uc1_png_has_no_header(store: Typestore) -> None:
    out = _decode(COMPRESSED, _compressed(store, "16UC1; png compressed ", _png(MM)))
    np.testing.assert_allclose(out, MM_M, rtol=1e-6, equal_nan=True)


@pytest.mark.parametrize("method", ["png", "rvl"])
def test_compressed_depth_32fc1_inverse_depth(store: Typestore, method: str) -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.3, 9.9, (24, 32)).astype(np.float32)
    depth[0, :5] = [np.nan, 10.0, 11.0, 0.8, 1.5]  # NaN and beyond depth_max are sent as 0
    q, a, b = _quantise(depth)
    payload = _png(q) if method == "png" else _rvl_payload(q)
    out = _decode(
        COMPRESSED, _compressed(store, f"32FC1; compressedDepth {method}", _depth_header(a, b) + payload)
    )
    valid = np.isfinite(depth) & (depth < 10.0)
    assert np.array_equal(np.isnan(out), ~valid)
    # quantisation: one step of q is depth^2 / a metres, and truncation loses at most one step
    np.testing.assert_array_less(np.abs(out[valid] - depth[valid]), depth[valid] ** 2 / a + 1e-5)
    assert out[0, 3] == pytest.approx(0.8, abs=1e-3) and out[0, 4] == pytest.approx(1.5, abs=1e-3)
    # exactly codec.cpp's decode: depthParam[0] / (value - depthParam[1]) in float
    expect = np.float32(a) / (q[valid].astype(np.float32) - np.float32(b))
    np.testing.assert_array_equal(out[valid], expect)


def test_compressed_depth_16uc1_rvl(store: Typestore) -> None:
    rng = np.random.default_rng(5)
    mm = rng.integers(300, 9000, (30, 40)).astype(np.uint16)
    mm[rng.random(mm.shape) < 0.3] = 0
    mm[5:9] = 0
    mm[-1, -7:] = 0  # ends in zeros
    data = _depth_header() + _rvl_payload(mm)
    out = _decode(COMPRESSED, _compressed(store, "16UC1; compressedDepth rvl", data))
    expect = np.where(mm == 0, np.nan, mm / 1000).astype(np.float32)
    np.testing.assert_allclose(out, expect, rtol=1e-6, equal_nan=True)


def test_rvl_stream_from_an_independent_encoder() -> None:
    # The PyPI `rvl` package (a C implementation of the same codec) compresses this array to
    # 0a000000 (its own uint32 pixel count) then the stream: the bytes below.
    values = np.array([0, 0, 5, 6, 0, 1000, 999, 0, 0, 0], np.uint16)
    stream = bytes.fromhex("2c21a1220030318f")
    np.testing.assert_array_equal(decode_rvl(stream, values.size), values)
    assert _rvl_compress(values) == stream


@given(arrays(np.uint16, st.integers(1, 300), elements=st.sampled_from([0, 0, 0, 1, 2, 900, 901, 65535])))
def test_rvl_round_trip(values: np.ndarray) -> None:
    np.testing.assert_array_equal(decode_rvl(_rvl_compress(values), values.size), values)


@pytest.mark.parametrize(
    ("compressed", "encoding"),
    [
        (False, "mono8"),
        (False, "rgb8"),
        (False, "16SC1"),
        (True, "jpeg"),
        (True, "rgb8; jpeg compressed bgr8"),
        (True, "32FC1; png compressed "),
        (True, "16UC1; compressedDepth zstd"),
        (True, "compressedDepth"),
        (True, "mono8; compressedDepth png"),
    ],
)
def test_unsupported_encoding_names_it_and_the_supported_ones(compressed: bool, encoding: str) -> None:
    img = ImageMessage(compressed, encoding, b"\x00" * 64, 4, 4, 8)
    with pytest.raises(DepthEncodingError) as info:
        decode_depth(img)
    text = str(info.value)
    assert repr(encoding) in text and "16UC1" in text and "32FC1; compressedDepth png" in text
    assert "\n" not in text and isinstance(info.value, EncodingError)


def _bad_png() -> bytes:
    good = _png(MM)
    return good[:-30]


@pytest.mark.parametrize(
    ("img", "needle"),
    [
        (ImageMessage(False, "16UC1", b"\x00" * 23, 4, 3, 8), "does not fit 4x3"),
        (ImageMessage(False, "32FC1", b"\x00" * 48, 4, 3, 8), "step 8"),
        (ImageMessage(False, "16UC1", b"", 0, 0, 0), "does not fit 0x0"),
        (ImageMessage(True, "16UC1; compressedDepth png", _depth_header()), "shorter than its 12-byte"),
        (ImageMessage(True, "16UC1; compressedDepth png", _depth_header() + b"notapng" * 5), "not a PNG"),
        (ImageMessage(True, "16UC1; compressedDepth png", _depth_header() + _bad_png()), "PNG"),
        (
            ImageMessage(
                True, "16UC1; compressedDepth png", _depth_header() + _png(MM).replace(b"IDAT", b"IDAx")
            ),
            "PNG",
        ),
        (
            ImageMessage(
                True, "16UC1; png compressed", cv2.imencode(".png", MM.astype(np.uint8))[1].tobytes()
            ),
            "uint8",
        ),
        (
            ImageMessage(True, "32FC1; compressedDepth png", _depth_header(0.0, 0.0) + _png(MM)),
            "quantisation",
        ),
        (ImageMessage(True, "16UC1; compressedDepth rvl", _depth_header() + b"\x01"), "image size"),
        (
            ImageMessage(
                True, "16UC1; compressedDepth rvl", _depth_header() + struct.pack("<II", 0, 5) + b"\0" * 8
            ),
            "image size 0x5",
        ),
        (
            ImageMessage(True, "16UC1; compressedDepth rvl", _depth_header() + _rvl_payload(MM)[:-4]),
            "RVL stream is corrupt",
        ),
        (
            ImageMessage(
                True,
                "16UC1; compressedDepth rvl",
                _depth_header() + struct.pack("<II", 2, 2) + _rvl_compress(MM),
            ),
            "more than 4",
        ),
    ],
    ids=[
        "raw-short",
        "raw-step-too-small",
        "raw-empty",
        "header-only",
        "not-png",
        "png-cut",
        "png-bad-chunk",
        "png-8-bit",
        "no-quantisation",
        "rvl-no-size",
        "rvl-zero-size",
        "rvl-cut",
        "rvl-overruns",
    ],
)
def test_corrupt_depth_frames(img: ImageMessage, needle: str, capfd: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(DepthFrameError, match=needle) as info:
        decode_depth(img)
    assert isinstance(info.value, FrameError) and "\n" not in str(info.value)
    assert "libpng" not in capfd.readouterr().err  # the decoder's own complaints do not reach the terminal


# --- intrinsics ----------------------------------------------------------------------------------------


def _info(store: Typestore, k: list[float], **kw: Any) -> Any:
    fields = {"D": [0.1, 0.0, 0.0, 0.0, 0.0], "K": k, "R": np.eye(3).reshape(-1), "P": np.zeros(12)}
    if not _ros1(store):
        fields = {name.lower(): v for name, v in fields.items()}
    roi = kw.pop("roi", (0, 0, 0, 0))
    msg = store.types[INFO](
        header=_header(store),
        height=kw.pop("height", 480),
        width=kw.pop("width", 640),
        distortion_model="plumb_bob",
        **{name: np.asarray(v, np.float64) for name, v in fields.items()},
        binning_x=kw.pop("binning_x", 0),
        binning_y=kw.pop("binning_y", 0),
        roi=store.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=roi[0], y_offset=roi[1], width=roi[2], height=roi[3], do_rectify=False
        ),
    )
    return _round_trip(store, msg, INFO)


K = [610.0, 0.0, 321.5, 0.0, 605.0, 239.25, 0.0, 0.0, 1.0]


@pytest.mark.parametrize(
    ("kw", "expect"),
    [
        ({}, Intrinsics(610.0, 605.0, 321.5, 239.25, 640, 480)),
        ({"binning_x": 2, "binning_y": 2}, Intrinsics(305.0, 302.5, 160.75, 119.625, 320, 240)),
        ({"roi": (100, 40, 320, 240)}, Intrinsics(610.0, 605.0, 221.5, 199.25, 320, 240)),
        ({"binning_x": 1, "binning_y": 4}, Intrinsics(610.0, 151.25, 321.5, 59.8125, 640, 120)),
    ],
    ids=["plain", "binned", "roi", "binned-y"],
)
def test_intrinsics_from_camera_info(store: Typestore, kw: dict[str, Any], expect: Intrinsics) -> None:
    assert Intrinsics.from_camera_info(_info(store, K, **kw)) == expect


def test_intrinsics_from_json_dict() -> None:
    msg = {
        "k": K,
        "width": 640,
        "height": 480,
        "roi": {"x_offset": 0, "y_offset": 0, "width": 0, "height": 0},
    }
    assert Intrinsics.from_camera_info(msg) == Intrinsics(610.0, 605.0, 321.5, 239.25, 640, 480)
    assert Intrinsics.from_camera_info({"K": K, "width": 640, "height": 480}).fx == 610.0


@pytest.mark.parametrize(
    ("msg", "needle"),
    [
        ({"k": [0.0] * 9, "width": 640, "height": 480}, "not calibrated"),
        ({"k": [610.0, 0, 320, 0, 0, 240, 0, 0, 1], "width": 640, "height": 480}, "not calibrated"),
        ({"k": [float("nan")] * 9, "width": 640, "height": 480}, "not calibrated"),
        ({"k": [1e-300, 0, 320, 0, 1e-300, 240, 0, 0, 1], "width": 640, "height": 480}, "not calibrated"),
        ({"k": [], "width": 640, "height": 480}, "no 3x3 camera matrix"),
        ({"width": 640, "height": 480}, "no 3x3 camera matrix"),
        ({"k": K, "width": 0, "height": 0}, "no image size"),
        ({"k": ["a"] * 9, "width": 640, "height": 480}, "malformed"),
    ],
    ids=["zero-k", "zero-fy", "nan-k", "tiny-focal", "empty-k", "no-k", "no-size", "not-numbers"],
)
def test_bad_camera_info(msg: dict[str, Any], needle: str) -> None:
    with pytest.raises(CameraInfoError, match=needle):
        Intrinsics.from_camera_info(msg)


def test_uncalibrated_rosbags_camera_info(store: Typestore) -> None:
    with pytest.raises(CameraInfoError, match="record a calibrated camera info"):
        Intrinsics.from_camera_info(_info(store, [0.0] * 9))


def test_intrinsics_scaled() -> None:
    intr = Intrinsics(610.0, 605.0, 320.0, 240.0, 640, 480).scaled(1280, 720)
    assert intr == Intrinsics(1220.0, 907.5, 640.0, 360.0, 1280, 720)


# --- box distance and size -----------------------------------------------------------------------------

BOX = (200.0, 100.0, 300.0, 260.0)  # x1, y1, x2, y2: 100 x 160 px


def _scene(w: int = 640, h: int = 480, box: tuple[float, ...] = BOX, scale: float = 1.0) -> np.ndarray:
    """A plane at 1.5 m and a diamond-shaped bunch at 0.8 m in the box (40% of the box's area)."""
    depth = np.full((h, w), 1.5, np.float32)
    x1, y1, x2, y2 = (v * scale for v in box)
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    a, b = (x2 - x1) / 2, (y2 - y1) / 2
    diamond = np.abs(xx - (x1 + x2) / 2) / a + np.abs(yy - (y1 + y2) / 2) / b <= 0.9
    depth[diamond] = 0.8
    return depth


def test_bunch_depth_from_the_box_centre_not_its_corners() -> None:
    depth = _scene()
    assert box_depth_m(depth, BOX) == pytest.approx(0.8)
    assert box_depth_m(depth, BOX, inner=1.0) == pytest.approx(1.5)  # the whole box: mostly background


def test_bunch_depth_with_holes() -> None:
    depth = _scene()
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.3
    depth[holes] = np.nan
    depth[rng.random(depth.shape) < 0.1] = 0.0
    assert box_depth_m(depth, BOX) == pytest.approx(0.8)
    depth[rng.random(depth.shape) < 0.9] = np.nan  # almost nothing left in the centre
    assert box_depth_m(depth, BOX) is None
    assert box_depth_m(depth, BOX, min_fraction=0.0) == pytest.approx(0.8)


def test_bunch_depth_in_a_depth_image_of_another_size() -> None:
    depth = _scene(320, 240, scale=0.5)  # the depth image at half the colour image's size
    assert box_depth_m(depth, BOX, image_size=(640, 480)) == pytest.approx(0.8)
    wrong = box_depth_m(depth, BOX)  # unscaled: the box lands elsewhere
    assert wrong == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("box", "expect"),
    [
        ((1.0, 1.0, 3.0, 3.0), None),  # a box 2 px wide has too few pixels
        ((700.0, 100.0, 800.0, 200.0), None),  # off the image
        ((300.0, 100.0, 200.0, 260.0), None),  # x2 < x1
        ((math.nan, 100.0, 300.0, 260.0), None),
        ((600.0, 400.0, 700.0, 560.0), 1.5),  # half off the image: the part on it
    ],
    ids=["tiny", "off-image", "inverted", "nan", "half-off"],
)
def test_box_depth_edge_boxes(box: tuple[float, float, float, float], expect: float | None) -> None:
    assert box_depth_m(_scene(), box) == expect


def test_box_depth_argument_checks() -> None:
    with pytest.raises(ValueError, match="inner"):
        box_depth_m(_scene(), BOX, inner=0.0)
    with pytest.raises(ValueError, match="2-D"):
        box_depth_m(np.zeros((4, 4, 3)), BOX)


def test_box_size_from_depth_and_focal_length() -> None:
    intr = Intrinsics(600.0, 640.0, 320.0, 240.0, 640, 480)
    width_cm, height_cm = box_size_cm(BOX, 0.8, intr)
    assert width_cm == pytest.approx(100 * 0.8 / 600 * 100)  # 13.33 cm
    assert height_cm == pytest.approx(160 * 0.8 / 640 * 100)  # 20 cm
    assert box_size_cm(BOX, 1.6, intr)[0] == pytest.approx(2 * width_cm)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="depth_m"):
            box_size_cm(BOX, bad, intr)


def test_bunch_from_a_compressed_depth_message_end_to_end(store: Typestore) -> None:
    """A plane at 1.5 m, a bunch at 0.8 m: its distance and size, from messages as read from a bag."""
    mm = np.round(_scene() * 1000).astype(np.uint16)
    mm[::7, ::5] = 0  # scattered holes
    msg = _compressed(store, "16UC1; compressedDepth png", _depth_header() + _png(mm))
    intr = Intrinsics.from_camera_info(_info(store, K))
    buffer = DepthBuffer()
    img = image_message(COMPRESSED, msg)
    buffer.add(img.stamp_ns, decode_depth(img))
    depth = buffer.nearest(STAMP + 20_000_000, 33_000_000)
    assert depth is not None
    d = box_depth_m(depth, BOX)
    assert d == pytest.approx(0.8)
    assert d is not None
    w_cm, h_cm = box_size_cm(BOX, d, intr)
    assert w_cm == pytest.approx(100 * 0.8 / 610 * 100) and h_cm == pytest.approx(160 * 0.8 / 605 * 100)


# --- the buffer ----------------------------------------------------------------------------------------


def _frame(v: float) -> np.ndarray:
    return np.full((2, 2), v, np.float32)


def test_buffer_nearest_within_tolerance() -> None:
    buf = DepthBuffer(max_frames=4)
    for stamp in (300, 100, 200):  # out of order
        buf.add(stamp, _frame(stamp))
    cases = [(100, 0, 100), (149, 60, 100), (151, 60, 200), (150, 60, 100), (260, 50, 300), (350, 40, None)]
    for stamp, tol, expect in cases:
        got = buf.nearest(stamp, tol)
        assert (None if got is None else int(got[0, 0])) == expect, (stamp, tol)


def test_buffer_keeps_the_latest_frames() -> None:
    buf = DepthBuffer(max_frames=3)
    for stamp in range(10):
        buf.add(stamp * 100, _frame(stamp))
    assert len(buf) == 3
    assert buf.nearest(0, 500) is None  # stamps 0..600 are gone
    got = buf.nearest(700, 0)
    assert got is not None and got[0, 0] == 7
    buf.add(800, _frame(42))  # the same stamp again replaces the frame
    got = buf.nearest(800, 0)
    assert len(buf) == 3 and got is not None and got[0, 0] == 42


def test_buffer_empty_and_bad_size() -> None:
    assert DepthBuffer().nearest(0, 10**9) is None
    with pytest.raises(ValueError, match="max_frames"):
        DepthBuffer(max_frames=0)
