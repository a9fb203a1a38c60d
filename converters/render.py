"""The tracks drawn onto the frames, as an MP4 (H.264: :mod:`converters.video`) for people without Foxglove.

From a processed folder (its ``annotated.mcap`` or ``annotated.bag``: the camera's images and the
``<image>/agrisort/annotations`` that ``process`` wrote, drawn as they are), or from a recording and its
``tracks.parquet`` (each frame's rows made into the same annotations with
:func:`agrisort_logs.rosmsgs.encode_annotations`). Either way a box is outlined in its track's colour with
a light fill and a ``#id`` label, and a coasting track is thinner and half transparent, labelled
``#id (coasting)``: what Foxglove's image panel shows. Every image of the camera becomes one video frame;
one frame can also be saved as a PNG.
"""

from __future__ import annotations

import itertools
import os
import shutil
import statistics
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from agrisort_logs.errors import EncodingError, FrameError, MessageError
from agrisort_logs.files import temp_folder_beside, write_atomic
from agrisort_logs.recording import (
    MessageDecoder,
    RawMessage,
    Recording,
    TopicInfo,
    decode_image,
    image_message,
    open_recording,
)
from agrisort_logs.rosmsgs import ANNOTATIONS_TYPE, encode_annotations, make_typestore
from converters.annotated import annotated_recording, pick_camera
from converters.draw import draw_annotations
from converters.errors import ConversionError, TracksSourceError, VideoError
from converters.footage import VIDEO_SUFFIXES
from converters.formats import check_fps
from converters.video import VideoWriter

__all__ = ["RenderInfo", "render_tracks"]

_FPS_SAMPLE = 50
_DEFAULT_FPS = 10.0
Frames = Iterator[tuple[RawMessage, Any]]
"""Each image message of the camera with the annotations to draw on it (None for none)."""


@dataclass(frozen=True)
class RenderInfo:
    """What was rendered.

    Attributes:
        video: The MP4, or None when only a PNG was asked for.
        png: The PNG of one frame, or None.
        image_topic: The camera drawn.
        frames: Video frames written (one per image message; a frame that does not decode repeats the one
            before, black at the start).
        fps: The video's frame rate.
        width: Frame width in pixels.
        height: Frame height in pixels.
        undecodable: Images that could not be decoded.
    """

    video: Path | None
    png: Path | None
    image_topic: str
    frames: int
    fps: float
    width: int
    height: int
    undecodable: int


def _from_annotations(rec: Recording, image: TopicInfo, ann: TopicInfo) -> Frames:
    """Each image with the annotations logged at its log time (the messages of one log time come together)."""
    decoder = MessageDecoder(rec.ros_version)
    at: int | None = None
    images: list[RawMessage] = []
    found: list[Any] = []

    def flush() -> Frames:
        yield from zip(images, found + [None] * (len(images) - len(found)), strict=False)

    for msg in rec.messages({image.id, ann.id}):
        if msg.log_time != at:
            yield from flush()
            at, images, found = msg.log_time, [], []
        if msg.topic_id == image.id:
            images.append(msg)
        else:
            found.append(decoder.decode(ann, msg.data))
    yield from flush()


def _table_rows(tracks: Path, image_topic: str | None) -> tuple[str, dict[int, dict[str, list[Any]]]]:
    """The camera of a tracks table and its rows by frame index."""
    cols = ["image_topic", "frame_index", "stamp_ns", "track_id", "x", "y", "w", "h", "score", "state"]
    try:
        table = pq.read_table(tracks, columns=cols).to_pydict()
    except (OSError, pa.ArrowException) as err:
        raise TracksSourceError(
            f"{tracks}: cannot read the tracks table ({err}); give a tracks.parquet"
        ) from err
    topics = sorted(set(table["image_topic"]))
    if image_topic is None:
        if len(topics) > 1:
            raise TracksSourceError(f"{tracks}: several cameras ({', '.join(topics)}); name one")
        if not topics:
            raise TracksSourceError(f"{tracks}: no tracks in the table; nothing to draw")
        image_topic = topics[0]
    elif image_topic not in topics:
        raise TracksSourceError(f"{tracks}: no tracks of {image_topic}; choose one of {', '.join(topics)}")
    frames: dict[int, dict[str, list[Any]]] = {}
    for k in range(len(table["frame_index"])):
        if table["image_topic"][k] == image_topic:
            row = frames.setdefault(int(table["frame_index"][k]), {c: [] for c in cols})
            for c in cols:
                row[c].append(table[c][k])
    return image_topic, frames


def _from_table(rec: Recording, image: TopicInfo, frames: dict[int, dict[str, list[Any]]]) -> Frames:
    """Each image with its tracks.parquet rows made into the annotations ``process`` writes."""
    store = make_typestore(2)
    for k, msg in enumerate(rec.messages({image.id})):
        rows = frames.get(k)
        if rows is None:
            yield msg, None
            continue
        x, y = np.array(rows["x"], np.float64), np.array(rows["y"], np.float64)
        boxes = np.stack([x, y, x + np.array(rows["w"]), y + np.array(rows["h"])], axis=1)
        data = encode_annotations(
            store,
            2,
            max(int(rows["stamp_ns"][0]), 0),
            boxes,
            np.array(rows["track_id"], np.int64),
            np.array([s == "coasting" for s in rows["state"]]),
            np.array(rows["score"], np.float64),
        )
        yield msg, store.deserialize_cdr(data, ANNOTATIONS_TYPE)


def _fps(rec: Recording, image: TopicInfo) -> float:
    """The camera's frame rate, from the log times of its first images."""
    times: list[int] = []
    for msg in rec.messages({image.id}):
        times.append(msg.log_time)
        if len(times) > _FPS_SAMPLE:
            break
    gaps = [b - a for a, b in itertools.pairwise(times) if b > a]
    return 1e9 / statistics.median(gaps) if gaps else _DEFAULT_FPS


def _decode(
    rec: Recording, image: TopicInfo, decoder: MessageDecoder, msg: RawMessage
) -> NDArray[np.uint8] | None:
    try:
        obj = decoder.decode(image, msg.data)
        frame = decode_image(image_message(image.msgtype, obj, encoding=image.encoding), grey=False).image
    except (MessageError, FrameError, EncodingError):
        return None
    if frame.ndim == 2:
        frame = np.asarray(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), np.uint8)
    return frame


def render_tracks(
    src: Path,
    out: Path | None,
    *,
    tracks: Path | None = None,
    image_topic: str | None = None,
    fps: float | None = None,
    width: int | None = None,
    frame: int | None = None,
    png: Path | None = None,
) -> RenderInfo:
    """Draw the tracks onto every frame of a camera and write them as an MP4 (and one frame as a PNG).

    Args:
        src: A processed folder or its annotated.mcap / annotated.bag; or, with ``tracks``, the recording
            that was processed.
        out: The MP4 (.mp4, .mov, .mkv, .avi) to write, whole or not at all; None for the PNG only.
        tracks: A tracks.parquet to draw instead of the recording's annotations.
        image_topic: The camera (needed when several were tracked).
        fps: The video's frame rate (default: the camera's, from its images' log times).
        width: Scale the frames to this width (the height in proportion), e.g. for a small picture.
        frame: The frame saved as ``png``: its 0-based index on the camera's topic (tracks.parquet's
            ``frame_index``).
        png: Where that frame goes: a PNG, or a JPEG (quality 85) where the name ends in .jpg or .jpeg.

    Returns:
        What was written.

    Raises:
        TracksSourceError: No annotations or tracks for the camera, or several cameras and none named.
        VideoError: No frame decodes, the MP4 cannot be written, or ``frame`` is past the last image.
        ConversionError: Bad options.
        RecordingError: The recording cannot be read.
    """
    if out is None and png is None:
        raise ConversionError("nothing to write: give an .mp4 path, or a frame and a PNG path")
    if (frame is None) != (png is None):
        raise ConversionError("a PNG needs both the frame index and the PNG path")
    if out is not None and out.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConversionError(f"{out}: give the video a .mp4 name (or .mov, .mkv, .avi)")
    if fps is not None:
        check_fps(fps)
    if width is not None and width < 16:
        raise ConversionError(f"the width must be at least 16 pixels, got {width}")
    path = Path(src) if tracks is not None else annotated_recording(Path(src))
    with open_recording(path) as rec:
        if tracks is not None:
            topic, rows = _table_rows(Path(tracks), image_topic)
            info = next((t for t in rec.topics.values() if t.topic == topic), None)
            if info is None:
                raise TracksSourceError(
                    f"{path}: no topic {topic}; give the recording {tracks} was made from"
                )
            frames = _from_table(rec, info, rows)
        else:
            cam = pick_camera(rec, image_topic, "annotations")
            assert cam.annotations is not None
            info = cam.image
            frames = _from_annotations(rec, info, cam.annotations)
        rate = fps or _fps(rec, info)
        return _render(rec, info, frames, out, rate, width, frame, png)


def _render(
    rec: Recording,
    image: TopicInfo,
    frames: Frames,
    out: Path | None,
    fps: float,
    width: int | None,
    frame: int | None,
    png: Path | None,
) -> RenderInfo:
    decoder = MessageDecoder(rec.ros_version)
    tmp_dir = temp_folder_beside(out) if out is not None else None
    writer: VideoWriter | None = None
    last: NDArray[np.uint8] | None = None
    written = bad = leading = 0
    size = (0, 0)
    saved = False
    try:
        for k, (msg, ann) in enumerate(frames):
            img = _decode(rec, image, decoder, msg)
            if img is None:
                bad += 1
                if last is None:
                    leading += 1
                    continue
                img = last
            else:
                scale = 1.0 if width is None else width / img.shape[1]
                if scale != 1.0:
                    h = max(2, round(img.shape[0] * scale / 2) * 2)
                    img = np.asarray(cv2.resize(img, (width or 0, h), interpolation=cv2.INTER_AREA), np.uint8)
                else:
                    img = img.copy()
                if ann is not None:
                    draw_annotations(img, ann, scale)
            if last is None:
                size = (img.shape[1], img.shape[0])
                if tmp_dir is not None and out is not None:
                    writer = VideoWriter(tmp_dir / out.name, fps, size)
                    for _ in range(leading):
                        writer.write(np.zeros_like(img))
                    written += leading
            last = img
            if writer is not None:
                writer.write(img)
                written += 1
            if k == frame and png is not None:
                jpeg = png.suffix.lower() in (".jpg", ".jpeg")
                params = [cv2.IMWRITE_JPEG_QUALITY, 85] if jpeg else []
                ok, buf = cv2.imencode(".jpg" if jpeg else ".png", img, params)
                if not ok:
                    raise VideoError(f"{png}: cannot encode frame {k} as {'JPEG' if jpeg else 'PNG'}")
                write_atomic(png, bytes(buf), what="the frame", hint="check the PNG path")
                saved = True
                if out is None:
                    break
        if last is None:
            raise VideoError(f"{rec.path}: no image of {image.topic} could be decoded; nothing to draw")
        if png is not None and not saved:
            raise VideoError(f"{rec.path}: no frame {frame} on {image.topic} (it has fewer images)")
        if writer is not None and out is not None and tmp_dir is not None:
            done, writer = writer, None
            done.close()
            os.replace(tmp_dir / out.name, out)
    finally:
        if writer is not None:
            writer.abandon()
        if tmp_dir is not None:
            shutil.rmtree(tmp_dir, ignore_errors=True)
    return RenderInfo(out, png if saved else None, image.topic, written, fps, size[0], size[1], bad)
