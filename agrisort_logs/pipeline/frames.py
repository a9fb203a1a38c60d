"""A recording's frames with their detections and decoded images: the short way in from Python.

:func:`read_frames` does what the first stages of ``process`` do (the reader, the detection source that
pairs each image with its Detection2DArray message, the image decoder) and yields one
:class:`CameraFrame` per image, in each camera's image order::

    for frame in read_frames("row.mcap"):
        print(frame.index, frame.image.shape, frame.boxes)
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.detect import (
    DEFAULT_TOLERANCE_NS,
    Detections,
    DetectionSource,
    Frame,
    ModelDetections,
    TopicDetections,
    valid_detections,
)
from agrisort_logs.errors import EncodingError, FrameError, MessageError
from agrisort_logs.recording import (
    MessageDecoder,
    decode_image,
    detection_topics,
    image_message,
    open_recording,
    pick_cameras,
)
from agrisort_logs.rosmsgs import decode_detections, make_typestore

__all__ = ["CameraFrame", "read_frames"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraFrame:
    """One decoded image of a camera with its detections.

    Attributes:
        topic: The camera's image topic.
        index: 0-based index in the camera's image order (an image that cannot be decoded is skipped,
            with a warning, and its index is not reused).
        stamp_ns: The image's header stamp in ns (its log time where the stamp is 0).
        log_time: The image message's log time in ns.
        frame_id: Its header frame id.
        image: The decoded image at full size: BGR (H, W, 3) uint8, or grey (H, W) with ``grey=True``.
        detections: Its detections (boxes [x1, y1, x2, y2] in the image's pixels), those with a NaN, empty,
            absurd or outside box dropped as ``process`` drops them.
    """

    topic: str
    index: int
    stamp_ns: int
    log_time: int
    frame_id: str
    image: NDArray[np.uint8]
    detections: Detections

    @property
    def boxes(self) -> NDArray[np.float64]:
        """(N, 4) [x1, y1, x2, y2] boxes in pixels."""
        return self.detections.boxes

    @property
    def scores(self) -> NDArray[np.float64]:
        """(N,) detection scores."""
        return self.detections.scores


def read_frames(
    path: str | Path,
    image_topics: str | Sequence[str] = (),
    detections_topics: str | Mapping[str, str] | None = None,
    *,
    grey: bool = False,
    detections: bool = True,
    pair_tolerance_s: float = DEFAULT_TOLERANCE_NS / 1e9,
) -> Iterator[CameraFrame]:
    """Yield a recording's frames, each with its detections and its decoded image.

    The cameras and their detections topics are chosen as ``process`` chooses them: the only colour
    image topic, and the only Detection2DArray topic (or the one in the camera's namespace). Each image is
    paired with the detections message whose header stamp is nearest its own within ``pair_tolerance_s``
    (unstamped messages in order); frames come out once their detections are settled, in each camera's
    image order (with several cameras, interleaved as they settle).

    Args:
        path: MCAP file, ROS 2 bag folder or ROS 1 bag.
        image_topics: The camera (or cameras) to read; empty: the recording's only colour image topic.
        detections_topics: The Detection2DArray topic of the only camera, or one per image topic.
        grey: Decode to grey instead of BGR.
        detections: False: yield every image with no detections (a recording without any).
        pair_tolerance_s: Largest difference between an image's stamp and its detections message's.

    Yields:
        One :class:`CameraFrame` per decoded image.

    Raises:
        RecordingError: The recording cannot be read.
        TopicError: A topic asked for is missing, or no camera can be chosen.
        EncodingError: A chosen topic's encoding cannot be decoded.
        UsageError: A camera has no detections topic (pass ``detections=False`` to read the images alone).
    """
    wanted = [image_topics] if isinstance(image_topics, str) else list(image_topics)
    given = {"": detections_topics} if isinstance(detections_topics, str) else dict(detections_topics or {})
    tolerance = round(pair_tolerance_s * 1e9)
    with open_recording(path) as rec:
        decoder = MessageDecoder(rec.ros_version, make_typestore(rec.ros_version))
        infos = pick_cameras(rec, decoder, wanted)
        det = detection_topics(rec, infos, given, {}) if detections else {}
        sources: dict[str, DetectionSource] = {}
        by_image: dict[int, str] = {}
        by_detections: dict[int, list[str]] = {}
        for info in infos:
            if info.topic in det:
                name = det[info.topic].topic
                ids = frozenset(t.id for t in rec.topics.values() if t.topic == name)
                sources[info.topic] = TopicDetections(name, ids, tolerance)
            else:  # every frame is ready at once, with no detections
                sources[info.topic] = ModelDetections("no detections")
            for i in sources[info.topic].topic_ids:
                by_detections.setdefault(i, []).append(info.topic)
            for t in rec.topics.values():
                if t.topic == info.topic and t.msgtype == info.msgtype:  # its connections
                    by_image[t.id] = info.topic
        read = dict.fromkeys(sources, 0)
        for msg in rec.messages():
            info = rec.topics[msg.topic_id]
            if msg.topic_id in by_image:
                topic = by_image[msg.topic_id]
                read[topic] += 1
                try:
                    img = image_message(info.msgtype, decoder.decode(info, msg.data), encoding=info.encoding)
                except (MessageError, FrameError) as err:
                    log.warning("%s: %s frame %d skipped: %s", path, topic, read[topic] - 1, err)
                    continue
                frame = Frame(read[topic] - 1, msg.log_time, img.stamp_ns or msg.log_time, img.frame_id, img)
                sources[topic].push_frame(frame)
                yield from _decoded(path, topic, sources[topic].ready(final=False), grey)
            elif msg.topic_id in by_detections:
                try:
                    d = decode_detections(decoder.decode(info, msg.data))
                except MessageError as err:
                    log.warning("%s: a detections message on %s skipped: %s", path, info.topic, err)
                    continue
                for topic in by_detections[msg.topic_id]:
                    found = Detections(d.boxes, d.scores, d.class_ids)
                    sources[topic].push_detections(d.stamp_ns, found, msg.log_time)
                    yield from _decoded(path, topic, sources[topic].ready(final=False), grey)
        for topic, source in sources.items():
            yield from _decoded(path, topic, source.ready(final=True), grey)


def _decoded(path: str | Path, topic: str, frames: list[Frame], grey: bool) -> Iterator[CameraFrame]:
    """The settled frames, decoded; a frame that cannot be decoded is skipped with a warning."""
    for frame in frames:
        try:
            decoded = decode_image(frame.image, grey=grey)
        except (EncodingError, FrameError) as err:
            log.warning("%s: %s frame %d skipped: %s", path, topic, frame.index, err)
            continue
        kept, _ = valid_detections(frame.detections, decoded.width, decoded.height)
        yield CameraFrame(
            topic, frame.index, frame.stamp_ns, frame.log_time, frame.frame_id, decoded.image, kept
        )
