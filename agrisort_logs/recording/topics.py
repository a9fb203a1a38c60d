"""Choosing what to track: a recording's camera topics and the detection topic of each camera."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from agrisort_logs.errors import EncodingError, FrameError, MessageError, TopicError, UsageError
from agrisort_logs.recording.images import (
    COLOR,
    DEPTH,
    IMAGE_TYPES,
    ImageKind,
    ImageMessage,
    image_kind,
    image_message,
)
from agrisort_logs.recording.messages import MessageDecoder
from agrisort_logs.recording.model import Recording, TopicInfo

__all__ = ["CameraTopic", "detection_topics", "find_cameras", "first_messages", "pick_cameras"]


def first_messages(rec: Recording, ids: set[int], decoder: MessageDecoder) -> dict[int, ImageMessage | None]:
    """The first message of each topic in ``ids``, read as an image (None where unreadable or absent)."""
    out: dict[int, ImageMessage | None] = {}
    if not ids:
        return out
    for msg in rec.messages(ids):
        if msg.topic_id in out:
            continue
        info = rec.topics[msg.topic_id]
        try:
            out[msg.topic_id] = image_message(
                info.msgtype, decoder.decode(info, msg.data), encoding=info.encoding
            )
        except (MessageError, FrameError, EncodingError):
            out[msg.topic_id] = None
        if len(out) == len(ids):
            break
    return out


@dataclass(frozen=True)
class CameraTopic:
    """An image topic of a recording.

    Attributes:
        info: The topic.
        kind: ``color``, ``grey``, ``depth``, or None when the encoding is unknown.
        first: Its first message read as an image, or None when it cannot be read.
    """

    info: TopicInfo
    kind: ImageKind | None
    first: ImageMessage | None


def find_cameras(rec: Recording, decoder: MessageDecoder) -> dict[str, CameraTopic]:
    """Image topics of a recording by name, with their kind from the first message's encoding or format."""
    ids = {t.id for t in rec.topics.values() if t.msgtype in IMAGE_TYPES and (t.count is None or t.count > 0)}
    first = first_messages(rec, ids, decoder)
    out: dict[str, CameraTopic] = {}
    for tid in sorted(ids):
        info = rec.topics[tid]
        img = first.get(tid)
        kind = None if img is None else image_kind(img.encoding, img.compressed)
        if kind is None and "depth" in info.topic.lower():
            kind = DEPTH
        out.setdefault(info.topic, CameraTopic(info, kind, img))
    return out


def pick_cameras(rec: Recording, decoder: MessageDecoder, wanted: list[str]) -> list[TopicInfo]:
    """The image topics to track: ``wanted``, or the recording's only colour image topic.

    Raises:
        TopicError: A wanted topic is missing or no image topic; no or several colour topics to choose from.
        EncodingError: A wanted topic is a depth stream or has an encoding this tool cannot decode.
    """
    cams = find_cameras(rec, decoder)
    listing = ", ".join(f"{t} ({c.kind or 'unknown'})" for t, c in cams.items()) or "none"
    if wanted:
        chosen = []
        for topic in wanted:
            if topic not in cams:
                names = {t.topic for t in rec.topics.values()}
                what = "is not an image topic" if topic in names else "is not in the recording"
                raise TopicError(f"{rec.path}: topic {topic} {what}; image topics: {listing}")
            cam = cams[topic]
            if cam.kind == DEPTH:
                raise EncodingError(f"{rec.path}: {topic} is a depth image topic; pick a colour image topic")
            if cam.kind is None:
                first = cam.first
                what = f"encoding {first.encoding!r}" if first is not None else "first message cannot be read"
                raise EncodingError(
                    f"{rec.path}: {topic}: image {what} is not supported; "
                    "use rgb8, bgr8, rgba8, bgra8, mono8, mono16, Bayer, YUV 4:2:2, jpeg or png"
                )
            chosen.append(cam.info)
        return chosen
    colour = [c.info for c in cams.values() if c.kind == COLOR]
    if len(colour) == 1:
        return colour
    if not colour:
        raise TopicError(
            f"{rec.path}: no colour image topic found (image topics: {listing}); use --image-topic"
        )
    raise TopicError(
        f"{rec.path}: several colour image topics ({listing}); pick them with --image-topic (repeatable)"
    )


def _namespace(topic: str) -> str:
    parts = [p for p in topic.split("/") if p]
    return parts[0] if len(parts) > 1 else ""


def detection_topics(
    rec: Recording, cams: list[TopicInfo], given_topics: dict[str, str], given_files: dict[str, Path]
) -> dict[str, TopicInfo]:
    """The Detection2DArray topic of each camera that has no detections file.

    Args:
        rec: The recording.
        cams: The cameras to track.
        given_topics: ``--detections-topic`` values by image topic ("" for the only camera).
        given_files: ``--detections`` files by image topic ("" for the only camera).

    Raises:
        UsageError: A camera has no detections, or the flags do not fit the cameras.
        TopicError: A named detections topic is missing or of another type.
    """
    by_name: dict[str, TopicInfo] = {}
    for t in rec.topics.values():
        by_name.setdefault(t.topic, t)
    det_like = {n: t for n, t in by_name.items() if t.msgtype.endswith("/Detection2DArray")}
    out: dict[str, TopicInfo] = {}
    given = dict(given_topics)
    if "" in given:
        if len(cams) > 1:
            raise UsageError(
                "--detections-topic needs the IMAGE_TOPIC=DETECTIONS_TOPIC form with several cameras"
            )
        given[cams[0].topic] = given.pop("")
    for image_topic, det_topic in given.items():
        if image_topic not in {c.topic for c in cams}:
            raise UsageError(f"--detections-topic names {image_topic}, which is not a processed image topic")
        if det_topic not in by_name:
            raise TopicError(
                f"{rec.path}: detections topic {det_topic} is not in the recording; "
                f"Detection2DArray topics: {', '.join(det_like) or 'none'}"
            )
        if det_topic not in det_like:
            raise TopicError(
                f"{rec.path}: {det_topic} is {by_name[det_topic].msgtype}, not a Detection2DArray"
            )
        out[image_topic] = det_like[det_topic]
    files = set(given_files)
    if len(cams) == 1 and "" in files:
        files = {cams[0].topic}
    for cam in cams:
        if cam.topic in out or cam.topic in files:
            continue
        if len(cams) == 1 and len(det_like) == 1:
            out[cam.topic] = next(iter(det_like.values()))
            continue
        same_ns = [t for n, t in det_like.items() if _namespace(n) and _namespace(n) == _namespace(cam.topic)]
        if len(same_ns) == 1:
            out[cam.topic] = same_ns[0]
            continue
        if not det_like:
            raise UsageError(
                f"{rec.path}: no detections for {cam.topic} (the recording has no Detection2DArray topic); "
                "give a YOLO model, --model best.onnx, or a file, --detections det.txt"
            )
        raise UsageError(
            f"{rec.path}: no detections for {cam.topic}; pass --detections-topic "
            f"(Detection2DArray topics: {', '.join(det_like)}), --model best.onnx or --detections det.txt"
        )
    return out
