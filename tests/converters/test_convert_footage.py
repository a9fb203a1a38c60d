"""Footage into recordings: a video file (its own timestamps), a folder of images, MOT sequences (the real
ones in ../shared/reference), read back with the mcap library and decoded with OpenCV."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from conftest import SHARED
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from converters.convert import ConvertOptions, convert
from converters.errors import ConversionError, InputKindError, VideoError
from converters.footage import images_to_recording, video_to_recording

W, H, N, FPS = 96, 64, 12, 12.5
MOT17 = SHARED / "reference" / "mot17_mini"


def _frame(k: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :] = (20 * k % 256, 100, 255 - 20 * k % 256)
    cv2.rectangle(img, (5 + 4 * k, 10), (25 + 4 * k, 40), (255, 255, 255), -1)
    return img


@pytest.fixture
def video(tmp_path: Path) -> Path:
    path = tmp_path / "phone.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), FPS, (W, H))
    assert writer.isOpened()
    for k in range(N):
        writer.write(_frame(k))
    writer.release()
    return path


def _messages(path: Path) -> dict[str, list[tuple[int, Any]]]:
    out: dict[str, list[tuple[int, Any]]] = {}
    with path.open("rb") as f:
        for _, ch, msg, obj in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            log_time_order=True
        ):
            out.setdefault(ch.topic, []).append((msg.log_time, obj))
    return out


def _stamp(obj: Any) -> int:
    return int(obj.header.stamp.sec) * 1_000_000_000 + int(obj.header.stamp.nanosec)


def _video_times(path: Path) -> list[float]:
    cap = cv2.VideoCapture(str(path))
    times = []
    while cap.read()[0]:
        times.append(cap.get(cv2.CAP_PROP_POS_MSEC))
    cap.release()
    return times


def test_a_video_becomes_a_recording_stamped_with_its_own_times(tmp_path: Path, video: Path) -> None:
    info = video_to_recording(video, tmp_path / "phone.mcap", start_ns=5_000_000_000)
    assert (info.frames, info.width, info.height, info.fps) == (N, W, H, FPS)
    assert info.detections_topic is None
    msgs = _messages(info.path)
    assert list(msgs) == ["/camera/color/image_raw/compressed"]
    images = msgs["/camera/color/image_raw/compressed"]
    times = _video_times(video)
    assert [_stamp(o) for _, o in images] == [5_000_000_000 + round((t - times[0]) * 1e6) for t in times]
    assert [t for t, _ in images] == [_stamp(o) for _, o in images]  # logged at their stamps
    for k in (0, N - 1):
        decoded = cv2.imdecode(np.frombuffer(images[k][1].data, np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == (H, W, 3)
        assert np.abs(decoded.astype(int) - _frame(k).astype(int)).mean() < 12  # mp4v, then JPEG


def test_a_video_with_detections_and_fewer_frames(tmp_path: Path, video: Path) -> None:
    det = tmp_path / "det.txt"
    det.write_text("1,-1,5,10,20,30,0.9\n1,-1,50,10,20,30,0.4\n3,-1,13,10,20,30,0.8\n")
    info = video_to_recording(video, tmp_path / "v.bag", fmt="ros1", detections=det, max_frames=4)
    assert info.frames == 4 and info.detections_topic == "/camera/detections"
    result = convert(video, tmp_path / "v2.mcap", options=ConvertOptions(detections=det, max_frames=4))
    msgs = _messages(result.output or Path())
    dets = msgs["/camera/detections"]
    assert [len(o.detections) for _, o in dets] == [2, 0, 1, 0]
    assert [_stamp(o) for _, o in dets] == [_stamp(o) for _, o in msgs["/camera/color/image_raw/compressed"]]
    box = dets[0][1].detections[0].bbox
    assert (box.center.position.x, box.center.position.y, box.size_x, box.size_y) == (15.0, 25.0, 20.0, 30.0)


def test_unreadable_videos_are_one_line_errors_and_leave_nothing(tmp_path: Path) -> None:
    fake = tmp_path / "notes.mp4"
    fake.write_text("not a video")
    with pytest.raises(VideoError, match=r"notes\.mp4"):
        video_to_recording(fake, tmp_path / "out.mcap")
    with pytest.raises(VideoError, match="no such video"):
        video_to_recording(tmp_path / "missing.mov", tmp_path / "out.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.mp4"]


def test_an_image_folder_in_natural_order(tmp_path: Path) -> None:
    folder = tmp_path / "shots"
    folder.mkdir()
    for k in range(N):
        cv2.imwrite(str(folder / f"frame_{k}.jpg"), _frame(k))
    (folder / "notes.txt").write_text("ignored")
    info = images_to_recording(folder, tmp_path / "shots.mcap", fps=4.0)
    images = _messages(info.path)["/camera/color/image_raw/compressed"]
    assert len(images) == N and info.fps == 4.0
    assert [_stamp(o) - _stamp(images[0][1]) for _, o in images] == [k * 250_000_000 for k in range(N)]
    for k in (2, 10):  # frame_10 after frame_9, not after frame_1; the JPEG bytes as they are
        assert bytes(images[k][1].data) == (folder / f"frame_{k}.jpg").read_bytes()


def test_png_images_stay_png(tmp_path: Path) -> None:
    folder = tmp_path / "png"
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"{k:03d}.png"), _frame(k))
    result = convert(folder, tmp_path / "png.mcap")
    assert result.source == "images" and result.target == "mcap"
    images = _messages(tmp_path / "png.mcap")["/camera/color/image_raw/compressed"]
    assert [o.format for _, o in images] == ["png"] * 3
    decoded = cv2.imdecode(np.frombuffer(images[1][1].data, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(decoded, _frame(1))  # lossless


@pytest.mark.skipif(not MOT17.is_dir(), reason="../shared/reference/mot17_mini is absent")
@pytest.mark.parametrize("name", ["MOT17-02-FRCNN", "MOT17-05-FRCNN", "MOT17-10-FRCNN"])
def test_real_mot_sequences(tmp_path: Path, name: str) -> None:
    seq = MOT17 / name
    frames = len(list((seq / "img1").glob("*.jpg")))  # a few of the sequence's frames are kept
    with pytest.raises(ConversionError, match=rf"seqLength=\d+, but .*img1 holds {frames} images"):
        convert(seq, tmp_path / "all.mcap")
    result = convert(seq, tmp_path / f"{name}.mcap", options=ConvertOptions(max_frames=frames))
    assert result.source == "mot-sequence" and result.details["frames"] == frames
    msgs = _messages(tmp_path / f"{name}.mcap")
    det = np.loadtxt(seq / "det" / "det.txt", delimiter=",", ndmin=2)
    counts = [int((det[:, 0] == k + 1).sum()) for k in range(frames)]
    assert [len(o.detections) for _, o in msgs["/camera/detections"]] == counts
    first = msgs["/camera/color/image_raw/compressed"][0][1]
    assert bytes(first.data) == (seq / "img1" / "000001.jpg").read_bytes()
    rate = float(
        next(line for line in (seq / "seqinfo.ini").read_text().splitlines() if "frameRate" in line)[10:]
    )
    assert _stamp(msgs["/camera/color/image_raw/compressed"][1][1]) - _stamp(first) == round(1e9 / rate)


def test_what_is_not_footage(tmp_path: Path) -> None:
    gt_only = SHARED / "reference" / "motmetrics" / "TUD-Campus"
    if gt_only.is_dir():  # ground truth and results, no frames
        with pytest.raises(InputKindError, match="TUD-Campus: not a recording"):
            convert(gt_only, tmp_path / "x.mcap")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputKindError, match="empty: not a recording"):
        convert(empty, tmp_path / "x.mcap")
    with pytest.raises(InputKindError, match="no such file"):
        convert(tmp_path / "nothing", tmp_path / "x.mcap")
