"""converters.recording: MOT sequences and frame streams to MCAP / ROS 2 / ROS 1 recordings, read back
with the real readers (mcap + mcap_ros2, rosbags)."""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from converters import ConversionError
from converters.messages import ROW_PADDING
from converters.recording import (
    DEFAULT_START_NS,
    FORMATS,
    RecordingInfo,
    sequence_to_recording,
    write_frames_recording,
)

W, H, N, FPS = 64, 48, 6, 10.0
PERIOD = round(1e9 / FPS)
DETS = {  # 1-based MOT frame -> rows (x, y, w, h, score); frame 3 has none
    1: [(5.0, 6.0, 10.0, 12.0, 0.9), (30.5, 20.25, 8.0, 9.0, 0.55)],
    2: [(6.0, 7.0, 10.0, 12.0, 0.8)],
    4: [(7.0, 8.0, 11.0, 13.0, 0.7)],
    5: [(8.0, 9.0, 11.0, 13.0, 0.6), (1.0, 2.0, 3.0, 4.0, 0.3), (40.0, 30.0, 5.0, 5.0, 0.95)],
    6: [(9.0, 10.0, 12.0, 14.0, 0.5)],
}


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("seq") / "Tiny"
    (root / "img1").mkdir(parents=True)
    (root / "det").mkdir()
    rng = np.random.default_rng(3)
    for k in range(1, N + 1):
        img = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        cv2.rectangle(img, (4 * k, 5), (4 * k + 20, 30), (20 * k, 200, 255 - 20 * k), -1)
        assert cv2.imwrite(str(root / "img1" / f"{k:06d}.jpg"), img)
    rows = [f"{f},-1,{x},{y},{w},{h},{s},-1,-1,-1\n" for f, r in DETS.items() for x, y, w, h, s in r]
    (root / "det" / "det.txt").write_text("".join(rows))
    (root / "seqinfo.ini").write_text(
        f"[Sequence]\nname=Tiny\nimDir=img1\nframeRate={FPS:g}\nseqLength={N}\n"
        f"imWidth={W}\nimHeight={H}\nimExt=.jpg\n"
    )
    return root


def _out(tmp_path: Path, fmt: str) -> Path:
    return tmp_path / "rec" / {"mcap": "r.mcap", "ros1": "r.bag"}.get(fmt, "r_bag")


def _bgr(seq: Path, k: int) -> np.ndarray[Any, Any]:
    img = cv2.imread(str(seq / "img1" / f"{k + 1:06d}.jpg"), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def _expected_pixels(seq: Path, k: int, image: str) -> np.ndarray[Any, Any]:
    bgr = _bgr(seq, k)
    if image == "mono8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if image == "bgr8":
        return bgr
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _xyxy(det: Any) -> tuple[float, float, float, float]:
    c = det.bbox.center
    cx, cy = (c.position.x, c.position.y) if hasattr(c, "position") else (c.x, c.y)
    w, h = det.bbox.size_x, det.bbox.size_y
    return (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def _score(det: Any) -> float:
    r = det.results[0]
    return float(r.hypothesis.score if hasattr(r, "hypothesis") else r.score)


def _check_image(msg: Any, seq: Path, k: int, image: str) -> None:
    if image == "jpeg":
        assert msg.format == "jpeg"
        assert bytes(msg.data) == (seq / "img1" / f"{k + 1:06d}.jpg").read_bytes()
        return
    if image == "png":
        assert msg.format == "png"
        decoded = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(decoded, _bgr(seq, k))
        return
    channels = 1 if image == "mono8" else 3
    assert (msg.width, msg.height) == (W, H)
    assert msg.encoding == ("rgb8" if image == "rgb8-padded" else image)
    step = W * channels + (ROW_PADDING if image == "rgb8-padded" else 0)
    assert msg.step == step
    data = np.frombuffer(bytes(msg.data), np.uint8)
    assert data.size == step * H
    pixels = data.reshape(H, step)[:, : W * channels].reshape((H, W, channels) if channels == 3 else (H, W))
    np.testing.assert_array_equal(pixels, _expected_pixels(seq, k, image))


def _check_detections(msg: Any, k: int) -> None:
    rows = DETS.get(k + 1, [])
    assert len(msg.detections) == len(rows)
    for det, (x, y, w, h, s) in zip(msg.detections, rows, strict=True):
        np.testing.assert_allclose(_xyxy(det), (x, y, x + w, y + h), atol=1e-9)
        assert _score(det) == pytest.approx(s)


def _read_any(path: Path) -> list[tuple[str, int, Any]]:
    """(topic, log time, message) of every message, in the reader's (log-time) order."""
    with AnyReader([path]) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def _check_recording(msgs: list[tuple[str, int, Any]], seq: Path, image: str, frames: list[int]) -> None:
    image_topic = "/camera/color/image_raw" + ("/compressed" if image in ("jpeg", "png") else "")
    imgs = [(t, m) for topic, t, m in msgs if topic == image_topic]
    dets = [(t, m) for topic, t, m in msgs if topic == "/camera/detections"]
    assert len(imgs) == len(dets) == len(frames)
    assert {topic for topic, _, _ in msgs} == {image_topic, "/camera/detections"}
    for k, (t, m), (td, d) in zip(frames, imgs, dets, strict=True):
        stamp = DEFAULT_START_NS + k * PERIOD
        assert t == td == _stamp_ns(m.header) == _stamp_ns(d.header) == stamp
        assert m.header.frame_id == d.header.frame_id == "camera_color_optical_frame"
        _check_image(m, seq, k, image)
        _check_detections(d, k)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("image", ["jpeg", "png", "rgb8", "bgr8", "mono8", "rgb8-padded"])
@pytest.mark.slow
def test_every_format_and_image_kind_reads_back_with_anyreader(
    seq: Path, tmp_path: Path, fmt: str, image: str
) -> None:
    out = _out(tmp_path, fmt)
    info = sequence_to_recording(seq, out, fmt=fmt, image=image)
    assert isinstance(info, RecordingInfo)
    assert (info.path, info.fmt, info.image, info.frames) == (out, fmt, image, N)
    assert (info.width, info.height, info.fps, info.start_ns) == (W, H, FPS, DEFAULT_START_NS)
    assert info.detections_topic == "/camera/detections"
    assert info.bytes > 0
    assert out.is_dir() == fmt.startswith("ros2-")
    assert sorted(p.name for p in out.parent.iterdir()) == [out.name]  # no temporary left behind
    _check_recording(_read_any(out), seq, image, list(range(N)))


def test_bare_mcap_with_mcap_reader_and_ros2_decoder(seq: Path, tmp_path: Path) -> None:
    out = _out(tmp_path, "mcap")
    sequence_to_recording(seq, out, image="jpeg", drop_frames=[2], detections_latency_ns=150_000_000)
    with out.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "sensor_msgs/msg/CompressedImage": "ros2msg",
            "vision_msgs/msg/Detection2DArray": "ros2msg",
        }
        assert all(b"MSG: std_msgs/Header" in s.data for s in summary.schemas.values())
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            "/camera/color/image_raw/compressed": "cdr",
            "/camera/detections": "cdr",
        }
        msgs = [(c.topic, m.log_time, m.publish_time, d) for _, c, m, d in reader.iter_decoded_messages()]
    frames = [0, 1, 3, 4, 5]
    imgs = [(t, d) for topic, t, _, d in msgs if topic == "/camera/color/image_raw/compressed"]
    dets = [(t, d) for topic, t, _, d in msgs if topic == "/camera/detections"]
    assert all(t == p for _, t, p, _ in msgs)
    assert len(imgs) == len(dets) == len(frames)
    for k, (t, m), (td, d) in zip(frames, imgs, dets, strict=True):
        stamp = DEFAULT_START_NS + k * PERIOD
        assert t == _stamp_ns(m.header) == _stamp_ns(d.header) == stamp
        assert td == stamp + 150_000_000
        _check_image(m, seq, k, "jpeg")
        _check_detections(d, k)


@pytest.mark.parametrize("fmt", FORMATS)
def test_native_readers_dropped_frames_latency_and_log_time_order(
    seq: Path, tmp_path: Path, fmt: str
) -> None:
    out = _out(tmp_path, fmt)
    lat = 250_000_000  # longer than the 100 ms frame period: detections arrive two frames late
    info = sequence_to_recording(
        seq, out, fmt=fmt, image="rgb8", drop_frames=(1, 4), detections_latency_ns=lat
    )
    frames = [0, 2, 3, 5]
    assert info.frames == len(frames)
    if fmt == "mcap":
        with out.open("rb") as fh:
            rows = [
                (c.topic, m.log_time, d)
                for _, c, m, d in make_reader(
                    fh, decoder_factories=[DecoderFactory()]
                ).iter_decoded_messages()
            ]
    else:
        ros1 = fmt == "ros1"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        with Reader1(out) if ros1 else Reader2(out) as reader:
            conns = list(reader.connections)
            for c in conns:  # register the bag's own definitions (vision_msgs is not in the stock stores)
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
            deser = store.deserialize_ros1 if ros1 else store.deserialize_cdr
            rows = [(c.topic, t, deser(raw, c.msgtype)) for c, t, raw in reader.messages()]
    times = [t for _, t, _ in rows]
    assert times == sorted(times)
    imgs = [(t, m) for topic, t, m in rows if topic == "/camera/color/image_raw"]
    dets = [(t, m) for topic, t, m in rows if topic == "/camera/detections"]
    assert [_stamp_ns(m.header) for _, m in imgs] == [DEFAULT_START_NS + k * PERIOD for k in frames]
    assert [t for t, _ in imgs] == [DEFAULT_START_NS + k * PERIOD for k in frames]
    assert [_stamp_ns(m.header) for _, m in dets] == [DEFAULT_START_NS + k * PERIOD for k in frames]
    assert [t for t, _ in dets] == [DEFAULT_START_NS + k * PERIOD + lat for k in frames]
    for k, (_, m), (_, d) in zip(frames, imgs, dets, strict=True):
        _check_image(m, seq, k, "rgb8")
        _check_detections(d, k)


@pytest.mark.parametrize(
    ("fmt", "compression", "chunk_size"),
    [
        ("mcap", "zstd", 4096),
        ("mcap", "lz4", None),
        ("ros2-mcap", "zstd", None),
        ("ros2-db3", "zstd", None),
        ("ros1", "lz4", 4096),
        ("ros1", "bz2", None),
    ],
)
def test_compression_and_chunk_size(
    seq: Path, tmp_path: Path, fmt: str, compression: str, chunk_size: int | None
) -> None:
    out = _out(tmp_path, fmt)
    sequence_to_recording(seq, out, fmt=fmt, image="mono8", compression=compression, chunk_size=chunk_size)
    _check_recording(_read_any(out), seq, "mono8", list(range(N)))


def test_options_topics_start_and_max_frames(seq: Path, tmp_path: Path) -> None:
    out = tmp_path / "o.mcap"
    info = sequence_to_recording(
        seq,
        out,
        image="bgr8",
        image_topic="/cam/img",
        detections_topic=None,
        frame_id="cam",
        start_ns=5_000_000_000,
        max_frames=4,
        drop_frames=[0],
    )
    assert (info.frames, info.image_topic, info.detections_topic) == (3, "/cam/img", None)
    msgs = _read_any(out)
    assert [topic for topic, _, _ in msgs] == ["/cam/img"] * 3
    assert [t for _, t, _ in msgs] == [5_000_000_000 + k * PERIOD for k in (1, 2, 3)]
    assert all(m.header.frame_id == "cam" for _, _, m in msgs)


def test_write_frames_recording_streams_arrays(seq: Path, tmp_path: Path) -> None:
    def frames() -> Iterator[tuple[int, Any, Any, Any]]:
        for k in (0, 1, 3):  # a gap at 2: a dropped frame
            rows = np.array(DETS.get(k + 1, []), dtype=np.float64).reshape(-1, 5)
            boxes = np.concatenate([rows[:, :2], rows[:, :2] + rows[:, 2:4]], axis=1)
            yield k, _bgr(seq, k), boxes, rows[:, 4]

    out = _out(tmp_path, "ros2-db3")
    info = write_frames_recording(frames(), out, fps=FPS, fmt="ros2-db3", image="rgb8-padded")
    assert (info.frames, info.width, info.height) == (3, W, H)
    _check_recording(_read_any(out), seq, "rgb8-padded", [0, 1, 3])
    jpg = write_frames_recording(frames(), tmp_path / "j.bag", fps=FPS, fmt="ros1", image="jpeg")
    assert (jpg.image_topic, jpg.frames, jpg.width, jpg.height) == (
        "/camera/color/image_raw/compressed",
        3,
        W,
        H,
    )
    with AnyReader([jpg.path]) as reader:
        first: Any = next(
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.msgtype.endswith("Image")
        )
    decoded = cv2.imdecode(np.frombuffer(bytes(first.data), np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None
    assert decoded.shape == (H, W, 3)
    assert np.abs(decoded.astype(int) - _bgr(seq, 0)).mean() < 8


@pytest.mark.parametrize("fmt", ["mcap", "ros2-mcap"])
def test_an_existing_recording_is_replaced(seq: Path, tmp_path: Path, fmt: str) -> None:
    out = _out(tmp_path, fmt)
    sequence_to_recording(seq, out, fmt=fmt, max_frames=2)
    info = sequence_to_recording(seq, out, fmt=fmt, max_frames=3)
    assert info.frames == 3
    assert sum(1 for topic, _, _ in _read_any(out) if topic.startswith("/camera/color")) == 3
    assert sorted(p.name for p in out.parent.iterdir()) == [out.name]


def test_missing_folder_is_a_conversion_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope"
    with pytest.raises(ConversionError, match="nope"):
        sequence_to_recording(missing, tmp_path / "r.mcap")
    assert not (tmp_path / "r.mcap").exists()


def test_a_corrupt_frame_leaves_no_output(seq: Path, tmp_path: Path) -> None:
    bad = tmp_path / "Bad"
    (bad / "img1").mkdir(parents=True)
    (bad / "det").mkdir()
    for p in (seq / "img1").iterdir():
        (bad / "img1" / p.name).write_bytes(p.read_bytes())
    (bad / "img1" / "000004.jpg").write_bytes(b"not a jpeg")
    (bad / "det" / "det.txt").write_text((seq / "det" / "det.txt").read_text())
    (bad / "seqinfo.ini").write_text((seq / "seqinfo.ini").read_text())
    for fmt in FORMATS:
        out = _out(tmp_path, fmt)
        with pytest.raises(ConversionError, match=re.escape("000004.jpg")):
            sequence_to_recording(bad, out, fmt=fmt, image="rgb8")
        assert not out.exists()
        assert list(out.parent.iterdir()) == []


def test_missing_image_and_missing_det_txt(seq: Path, tmp_path: Path) -> None:
    short = tmp_path / "Short"
    (short / "img1").mkdir(parents=True)
    (short / "seqinfo.ini").write_text((seq / "seqinfo.ini").read_text())
    (short / "img1" / "000001.jpg").write_bytes((seq / "img1" / "000001.jpg").read_bytes())
    with pytest.raises(ConversionError, match=re.escape("det.txt")):
        sequence_to_recording(short, tmp_path / "a.mcap")
    with pytest.raises(
        ConversionError, match=r"seqLength=6, but .*img1 holds 1 images \(the last one frame 1\)"
    ):
        sequence_to_recording(short, tmp_path / "a.mcap", detections_topic=None)
    (short / "img1" / "000006.jpg").write_bytes((seq / "img1" / "000006.jpg").read_bytes())
    with pytest.raises(ConversionError, match=re.escape("000002.jpg")):  # frame 6 is there, 2 to 5 not
        sequence_to_recording(short, tmp_path / "a.mcap", detections_topic=None)
    info = sequence_to_recording(short, tmp_path / "a.mcap", detections_topic=None, max_frames=1)
    assert info.frames == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fmt": "hdf5"}, "format"),
        ({"image": "yuv422"}, "image kind"),
        ({"detections_latency_ns": -1}, "latency"),
        ({"fmt": "ros2-db3", "chunk_size": 1024}, "chunk_size"),
        ({"fmt": "ros2-db3", "compression": "lz4"}, "compression"),
        ({"drop_frames": range(N)}, "no frames"),
        ({"image_topic": "/camera/detections"}, "differ"),
    ],
)
def test_bad_options(seq: Path, tmp_path: Path, kwargs: dict[str, Any], match: str) -> None:
    out = tmp_path / "x" / "r.mcap"
    with pytest.raises(ConversionError, match=match):
        sequence_to_recording(seq, out, **kwargs)
    assert not out.exists()
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_refuses_to_replace_a_folder_that_is_not_a_bag(seq: Path, tmp_path: Path) -> None:
    keep = tmp_path / "data"
    keep.mkdir()
    (keep / "precious.txt").write_text("x")
    with pytest.raises(ConversionError, match="not a ROS 2 bag"):
        sequence_to_recording(seq, keep, fmt="ros2-mcap")
    assert (keep / "precious.txt").is_file()


@pytest.mark.parametrize("fmt", FORMATS)
def test_frame_stream_errors_leave_no_output(seq: Path, tmp_path: Path, fmt: str) -> None:
    img = _bgr(seq, 0)
    none = (np.zeros((0, 4)), np.zeros(0))

    def failing() -> Iterator[tuple[int, Any, Any, Any]]:
        yield 0, img, *none
        yield 1, img, *none
        raise RuntimeError("camera unplugged")

    out = _out(tmp_path, fmt)
    with pytest.raises(RuntimeError, match="unplugged"):
        write_frames_recording(failing(), out, fps=FPS, fmt=fmt)
    with pytest.raises(ConversionError, match="must increase"):
        write_frames_recording([(0, img, *none), (0, img, *none)], out, fps=FPS, fmt=fmt)
    with pytest.raises(ConversionError, match="first frame was 64x48"):
        write_frames_recording([(0, img, *none), (1, img[:10], *none)], out, fps=FPS, fmt=fmt, image="png")
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


@pytest.mark.parametrize("command", ["convert", "track"])
def test_a_seqlength_of_billions_fails_at_once_naming_it(
    seq: Path, tmp_path: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from agrisort_logs.cli import main

    big = tmp_path / "Big"
    shutil.copytree(seq, big)
    ini = big / "seqinfo.ini"
    ini.write_text(re.sub(r"seqLength=\d+", "seqLength=4000000000", ini.read_text()))
    argv = (
        [str(big), str(tmp_path / "big.mcap")] if command == "convert" else [str(big), "--out", str(tmp_path)]
    )
    assert main([command, *argv]) == (2 if command == "convert" else 1)  # track: that sequence failed
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{ini}: seqLength=4000000000, but" in err[0], err
    assert not (tmp_path / "big.mcap").exists() and not (tmp_path / "Big.txt").exists()


def test_a_malformed_det_txt_hint_names_what_the_command_line_can_do(seq: Path, tmp_path: Path) -> None:
    bad = tmp_path / "Bad"
    shutil.copytree(seq, bad)
    (bad / "det" / "det.txt").write_text("1,-1,x,2,3,4,0.9\n")
    with pytest.raises(ConversionError, match="move it aside to convert the images alone") as caught:
        sequence_to_recording(bad, tmp_path / "a.mcap")
    assert "detections_topic" not in str(caught.value)
