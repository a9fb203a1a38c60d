"""Image messages: classification, raw and compressed decoding, Foxglove encodings, reduced JPEG decode."""

from __future__ import annotations

import base64
import logging
import os
import struct
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from recordings import (
    COMPRESSED,
    DET_TOPIC,
    DETECTIONS_TYPE,
    FRAMES,
    McapTopic,
    camera_messages,
    frame_jpegs,
    render,
    write_mcap,
)

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.errors import EncodingError, FrameError
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording.imagedecode import (
    _StderrCapture,
    compressed_size,
    decode_image,
    flush_stderr,
    jpeg_size,
    reduction_for,
)
from agrisort_logs.recording.images import COLOR, DEPTH, GREY, ImageMessage, image_kind, image_message
from converters.recording import sequence_to_recording

SHARED = Path(__file__).resolve().parents[2].parent / "shared"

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


@pytest.mark.parametrize("pad", [0, 7, 64], ids=lambda p: f"pad{p}")
@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "bgra8", "rgba8"])
def test_raw_grey_straight_from_the_buffer(encoding: str, pad: int) -> None:
    """Grey from the message's bytes (a strided view, no colour copy) is grey from a contiguous copy."""
    rng = np.random.default_rng(3)
    px = rng.integers(0, 256, (48, 64, 4 if encoding.endswith("a8") else 3), dtype=np.uint8)
    code = {"bgr8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_RGB2GRAY}.get(
        encoding, cv2.COLOR_BGRA2GRAY if encoding == "bgra8" else cv2.COLOR_RGBA2GRAY
    )
    msg = _raw(px, encoding, pad)
    frame = decode_image(replace(msg, data=np.frombuffer(msg.data, np.uint8)), grey=True)
    assert (frame.width, frame.height) == (64, 48) and frame.image.dtype == np.uint8
    assert np.array_equal(frame.image, cv2.cvtColor(px, code))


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


@pytest.mark.slow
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


# ----------------------------------------------------------------------------------------------------------
# Corrupt JPEGs that libjpeg decodes with a warning are frame errors, and nothing reaches stderr
# ----------------------------------------------------------------------------------------------------------

DECODER_LINES = ("Corrupt JPEG", "Premature end", "JPEG", "[ WARN", "[ERROR", "libpng")


def _scan_start(jpg: bytes) -> int:
    """Offset of the entropy-coded data: just after the start-of-scan segment."""
    sos = jpg.index(b"\xff\xda")
    length: int = struct.unpack_from(">H", jpg, sos + 2)[0]
    return sos + 2 + length


def corrupt(jpg: bytes, how: str) -> bytes:
    """A cv2-encoded JPEG damaged the ways files and messages get damaged; each still starts as a JPEG."""
    mid = len(jpg) // 2
    if how == "zeroed-middle":  # 3000 bytes zeroed; the end-of-image marker is still there
        return jpg[:mid] + bytes(3000) + jpg[mid + 3000 :]
    if how == "cut-60":
        return jpg[: len(jpg) * 6 // 10]
    if how == "cut-60-eoi":  # cut short, then an end-of-image marker (a writer that closed the file)
        return jpg[: len(jpg) * 6 // 10] + b"\xff\xd9"
    if how == "flipped":  # every 97th byte of the middle of the entropy data XOR 0x5a
        data = bytearray(jpg)
        start = _scan_start(jpg)
        for k in range(start + (len(jpg) - start) // 3, len(jpg) - (len(jpg) - start) // 3, 97):
            data[k] ^= 0x5A
        return bytes(data)
    raise AssertionError(how)


CORRUPTIONS = ["zeroed-middle", "cut-60", "cut-60-eoi", "flipped"]


@pytest.fixture(scope="module")
def frame_jpg(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """A real cv2-encoded 1280x720 frame of the demo row."""
    seq = render_demo(tmp_path_factory.mktemp("big"), DemoSpec(frames=1, width=1280, height=720, bunches=14))
    return (seq / "img1" / "000001.jpg").read_bytes()


@pytest.mark.parametrize("how", CORRUPTIONS)
@pytest.mark.parametrize(
    ("grey", "reduce"), [(False, 1), (True, 1), (True, 2), (True, 4), (True, 8), (False, 4)]
)
def test_corrupt_jpeg_is_a_frame_error_and_prints_nothing(
    frame_jpg: bytes, how: str, grey: bool, reduce: int, capfd: pytest.CaptureFixture[str]
) -> None:
    bad = corrupt(frame_jpg, how)
    assert bad[:2] == b"\xff\xd8" and jpeg_size(bad) == (1280, 720)
    with pytest.raises(FrameError, match=r"cut short|corrupt"):
        decode_image(ImageMessage(True, "jpeg", bad), grey=grey, reduce=reduce)
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")


def _valid_jpegs(demo_seq: Path) -> list[tuple[str, bytes]]:
    """A few hundred real JPEGs: the demo frames as written, re-encoded (qualities, progressive, 4:4:4), and
    the shared sample images when present."""
    out = []
    for p in sorted((demo_seq / "img1").glob("*.jpg")):
        data = p.read_bytes()
        out.append((p.name, data))
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None
        k = int(p.stem)
        params = [
            [cv2.IMWRITE_JPEG_QUALITY, 30 + k],
            [cv2.IMWRITE_JPEG_PROGRESSIVE, 1],
            [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
            [cv2.IMWRITE_JPEG_RST_INTERVAL, 4, cv2.IMWRITE_JPEG_OPTIMIZE, 1],
        ][k % 4]
        out.append((f"{p.name} {params}", _encode(img, params)))
        out.append((f"{p.name} grey", _encode(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), [])))
    shared = SHARED / "models" / "images"
    out += [(p.name, p.read_bytes()) for p in sorted(shared.glob("*.jpg"))] if shared.is_dir() else []
    return out


def _encode(img: np.ndarray, params: list[int]) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, params)
    assert ok
    return buf.tobytes()


@pytest.mark.slow
def test_valid_jpegs_decode_exactly_as_opencv_does(demo_seq: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """No false positives: every valid JPEG decodes at every scale, to OpenCV's own pixels."""
    jpegs = _valid_jpegs(demo_seq)
    assert len(jpegs) >= 180
    flags = {
        (True, 1): cv2.IMREAD_GRAYSCALE,
        (False, 1): cv2.IMREAD_COLOR,
        (True, 2): cv2.IMREAD_REDUCED_GRAYSCALE_2,
        (True, 4): cv2.IMREAD_REDUCED_GRAYSCALE_4,
        (True, 8): cv2.IMREAD_REDUCED_GRAYSCALE_8,
    }
    for name, data in jpegs:
        for (grey, reduce), flag in flags.items():
            got = decode_image(ImageMessage(True, "jpeg", data), grey=grey, reduce=reduce)
            want = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
            assert want is not None
            assert np.array_equal(got.image, want), (name, grey, reduce)
    assert capfd.readouterr() == ("", "")


def test_stderr_written_during_a_decode_reaches_stderr(
    frame_jpg: bytes, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """What another thread writes to fd 2 while a frame decodes (a logged warning, a progress bar) is not
    lost, and not mistaken for libjpeg's complaint; libjpeg's line itself is kept off."""
    real = cv2.imdecode

    def noisy(arr: np.ndarray, flag: int) -> np.ndarray | None:
        os.write(2, b"\r 50%|#####     | frame 5\nagrisort-logs: warning: from elsewhere\n")
        return real(arr, flag)

    monkeypatch.setattr(cv2, "imdecode", noisy)
    assert decode_image(ImageMessage(True, "jpeg", frame_jpg), reduce=2).image.shape == (360, 640)
    assert capfd.readouterr().err == "\r 50%|#####     | frame 5\nagrisort-logs: warning: from elsewhere\n"
    with pytest.raises(FrameError, match="Corrupt JPEG data"):
        decode_image(ImageMessage(True, "jpeg", corrupt(frame_jpg, "zeroed-middle")), reduce=2)
    assert capfd.readouterr().err == "\r 50%|#####     | frame 5\nagrisort-logs: warning: from elsewhere\n"


def test_decoding_on_threads_while_another_writes_to_stderr(
    frame_jpg: bytes, capfd: pytest.CaptureFixture[str]
) -> None:
    """Decodes on worker threads (as process runs them) against a thread writing to fd 2 all along: every
    frame gets its own verdict and every line written by the other thread arrives."""
    stop = threading.Event()
    written: list[str] = []

    def writer() -> None:
        while not stop.is_set() or len(written) < 50:
            line = f"line {len(written)}\n"
            os.write(2, line.encode())
            written.append(line)

    jpegs = [corrupt(frame_jpg, "zeroed-middle") if k % 5 == 2 else frame_jpg for k in range(40)]

    def verdict(data: bytes) -> bool:
        try:
            decode_image(ImageMessage(True, "jpeg", data), reduce=4)
        except FrameError:
            return False
        return True

    t = threading.Thread(target=writer)
    t.start()
    try:
        with ThreadPoolExecutor(3) as pool:
            verdicts = list(pool.map(verdict, jpegs))
    finally:
        stop.set()
        t.join()
    assert verdicts == [k % 5 != 2 for k in range(40)]
    flush_stderr()  # what the writer wrote just as the last decode gave fd 2 back
    err = capfd.readouterr().err
    assert sorted(err.splitlines(keepends=True)) == sorted(written)


@pytest.mark.parametrize(
    ("writes", "expected"),
    [
        pytest.param([b"line 1\nline 2 par"], [b"line 1\n"], id="a-line-still-landing-waits"),
        pytest.param([b"line 1\nline 2 par", b"tial\n"], [b"line 1\n", b"line 2 partial\n"], id="then-whole"),
        pytest.param([b"\r 50%|#####"], [b"\r"], id="a-bar-waits-for-its-next-return"),
        pytest.param([b" 40%\r 50%"], [b" 40%\r"], id="a-bar-up-to-its-last-return"),
        pytest.param(
            [b"Premature end of JPEG file"], [b"Premature end of JPEG file"], id="a-decoder-line-is-whole"
        ),
    ],
)
def test_the_capture_passes_on_whole_lines(writes: list[bytes], expected: list[bytes]) -> None:
    """Another thread's write into the capture file can still be landing when it is read (a page at a
    time): what is read is cut after the last line's end, and the rest waits for the next read."""
    capture = _StderrCapture()
    sink = capture._sink_fd()
    got = []
    for w in writes:
        os.write(sink, w)
        got.append(capture._new_output(sink))
    assert got == expected
    rest = b"".join(writes)[sum(len(g) for g in got) :]
    assert capture._new_output(sink, final=True) == rest  # the end of a run passes on what is left


@pytest.mark.slow
def test_process_skips_and_counts_corrupt_jpegs_and_prints_no_decoder_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """A frame with 3000 bytes zeroed in the middle (its end-of-image marker intact), one cut short with an
    end-of-image marker after the cut, and one with flipped bytes are skipped, counted and named."""
    seq = render(tmp_path / "seq")
    jpegs = frame_jpegs(seq)
    bad = {3: "zeroed-middle", 6: "cut-60-eoi", 8: "flipped"}
    for k, how in bad.items():
        jpegs[k] = corrupt(jpegs[k], how)
    topic = "/camera/color/image_raw/compressed"
    path = write_mcap(
        tmp_path / "damaged.mcap",
        [McapTopic(topic, COMPRESSED), McapTopic(DET_TOPIC, DETECTIONS_TYPE)],
        camera_messages(seq, 0, 1, jpegs=jpegs),
    )
    with caplog.at_level(logging.WARNING):
        summary = process_recording(path, tmp_path / "out", ProcessOptions())
    cam = summary.cameras[0]
    assert (cam.frames_read, cam.frames_skipped, cam.frames_decoded) == (FRAMES, 3, FRAMES - 3)
    assert sorted(s["frame_index"] for s in cam.skipped) == sorted(bad)
    assert all("corrupt" in s["reason"] for s in cam.skipped)
    err = capfd.readouterr().err
    assert not [line for line in err.splitlines() if any(m in line for m in DECODER_LINES)], err
    warned = [r.getMessage() for r in caplog.records if "skipped" in r.getMessage()]
    assert [any(f"frame {k} skipped" in w for w in warned) for k in sorted(bad)] == [True] * 3
