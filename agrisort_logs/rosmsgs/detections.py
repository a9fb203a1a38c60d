"""``vision_msgs/msg/Detection2DArray``: detections and tracks, encoded and decoded.

:func:`encode_detections` writes the released layout of the recording's ROS version (vision_msgs 4.x for
ROS 2 Humble, 0.0.2 for ROS 1 Noetic; see :mod:`agrisort_logs.rosmsgs.definitions`).
:func:`decode_detections` reads a deserialised ``Detection2DArray`` of any of these layouts, and of the
ROS 2 Foxy/Galactic (2.x/3.x) layouts, by duck typing.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError
from agrisort_logs.rosmsgs.building import as_boxes, as_vector, new_message, serialize, time_message
from agrisort_logs.rosmsgs.cdrwrite import detections_cdr, fits
from agrisort_logs.rosmsgs.definitions import DETECTIONS_TYPE, check_version
from tracker.boxes import cxcywh_to_xyxy, xyxy_to_cxcywh

__all__ = ["DetectionsMessage", "best_of", "decode_detections", "encode_detections"]


def _header(store: Typestore, ros_version: int, stamp_ns: int, frame_id: str) -> Any:
    stamp = time_message(store, stamp_ns)
    if ros_version == 1:
        return new_message(store, "std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)
    return new_message(store, "std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def _identity_pose(store: Typestore) -> Any:
    pose = new_message(
        store,
        "geometry_msgs/msg/Pose",
        position=new_message(store, "geometry_msgs/msg/Point", x=0.0, y=0.0, z=0.0),
        orientation=new_message(store, "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return new_message(
        store, "geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36, dtype=np.float64)
    )


def _empty_image(store: Typestore, header: Any) -> Any:
    return new_message(
        store,
        "sensor_msgs/msg/Image",
        header=header,
        height=0,
        width=0,
        encoding="",
        is_bigendian=0,
        step=0,
        data=np.zeros(0, dtype=np.uint8),
    )


def encode_detections(
    store: Typestore,
    ros_version: int,
    stamp_ns: int,
    frame_id: str,
    boxes: NDArray[Any],
    scores: NDArray[Any],
    ids: list[str] | None = None,
    class_id: str = "grape",
    class_ids: list[str] | None = None,
    *,
    direct: bool | None = None,
) -> bytes:
    """Serialise boxes as a ``vision_msgs/msg/Detection2DArray``.

    Every ``Detection2D`` gets the array's header, a bounding box with the box centre and size (theta 0),
    and one result with ``class_id`` and the box score and an identity pose with zero covariance.

    ROS 2 (vision_msgs 4.x): the centre is ``bbox.center.position``, the class
    ``results[0].hypothesis.class_id`` and the track id ``Detection2D.id``. ROS 1 (vision_msgs 0.0.2, Noetic):
    the centre is ``bbox.center.x/y`` and the ``source_img`` an empty image. The Noetic ``Detection2D`` has
    no id field, so a numeric track id goes in the integer ``results[0].id``, where ROS 1 trackers put it;
    without ids that field is ``int(class_id)`` when ``class_id`` is numeric, else 0.

    Args:
        store: Typestore from :func:`make_typestore` for ``ros_version``.
        ros_version: 2 for CDR bytes, 1 for ROS 1 bytes.
        stamp_ns: Header timestamp in nanoseconds.
        frame_id: Header frame id (usually the camera's optical frame).
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels.
        scores: ``(N,)`` scores.
        ids: ``N`` track ids as strings, or ``None`` for empty ids.
        class_id: Class of every detection.
        class_ids: ``N`` classes, one per detection, instead (a model's).
        direct: Whether ``store`` holds the layout that :mod:`~agrisort_logs.rosmsgs.cdrwrite` packs
            directly (its :func:`~agrisort_logs.rosmsgs.cdrwrite.fits`, which a caller writing many frames
            asks once); None: ask here.

    Returns:
        The serialised message.

    Raises:
        MessageError: Bad version, misshaped inputs, negative stamp or a serialisation failure.
    """
    check_version(ros_version)
    arr = as_boxes(boxes)
    n = arr.shape[0]
    score_arr = as_vector(scores, n, "scores", np.float64)
    track_ids = [""] * n if ids is None else [str(i) for i in ids]
    if len(track_ids) != n:
        raise MessageError(f"ids has {len(track_ids)} entries for {n} boxes")

    classes = [class_id] * n if not class_ids else [str(c) for c in class_ids]
    if len(classes) != n:
        raise MessageError(f"class_ids has {len(classes)} entries for {n} boxes")
    detections: list[Any] = []
    centred = xyxy_to_cxcywh(arr).tolist()
    if ros_version == 2 and (fits(store, DETECTIONS_TYPE) if direct is None else direct):
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise MessageError(f"negative timestamp {stamp_ns} ns")
        try:
            return detections_cdr(
                *divmod(stamp_ns, 1_000_000_000),
                frame_id,
                list(zip(centred, score_arr.tolist(), track_ids, classes, strict=True)),
            )
        except (struct.error, UnicodeEncodeError) as err:  # as rosbags' serialiser refuses them
            raise MessageError(f"cannot serialise {DETECTIONS_TYPE}: {err}") from err
    rows = zip(centred, score_arr.tolist(), track_ids, classes, strict=True)
    # what every detection of one message has alike is built once and shared (the same bytes)
    header = _header(store, ros_version, stamp_ns, frame_id)
    pose = _identity_pose(store)
    source_img = _empty_image(store, header) if ros_version == 1 else None
    for (cx, cy, w, h), score, track_id, class_id in rows:
        if ros_version == 2:
            center = new_message(
                store,
                "vision_msgs/msg/Pose2D",
                position=new_message(store, "vision_msgs/msg/Point2D", x=cx, y=cy),
                theta=0.0,
            )
            hypothesis = new_message(
                store, "vision_msgs/msg/ObjectHypothesis", class_id=class_id, score=score
            )
            result = new_message(
                store,
                "vision_msgs/msg/ObjectHypothesisWithPose",
                hypothesis=hypothesis,
                pose=pose,
            )
            extra: dict[str, Any] = {"id": track_id}
        else:
            center = new_message(store, "geometry_msgs/msg/Pose2D", x=cx, y=cy, theta=0.0)
            if ids is not None and track_id.strip().isdigit():
                numeric = int(track_id)
            else:
                numeric = int(class_id) if class_id.strip().lstrip("+-").isdigit() else 0
            result = new_message(
                store,
                "vision_msgs/msg/ObjectHypothesisWithPose",
                id=numeric,
                score=score,
                pose=pose,
            )
            extra = {"source_img": source_img}
        bbox = new_message(store, "vision_msgs/msg/BoundingBox2D", center=center, size_x=w, size_y=h)
        detections.append(
            new_message(
                store, "vision_msgs/msg/Detection2D", header=header, results=[result], bbox=bbox, **extra
            )
        )
    message = new_message(store, DETECTIONS_TYPE, header=header, detections=detections)
    return serialize(store, message, DETECTIONS_TYPE, ros_version)


# --------------------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DetectionsMessage:
    """The content of one ``Detection2DArray`` that the tracker uses.

    Attributes:
        stamp_ns: Header timestamp in nanoseconds.
        frame_id: Header frame id.
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels (float64).
        scores: ``(N,)`` score of each detection's best hypothesis; 1.0 for a detection without results.
        class_ids: Class of each detection's best hypothesis as a string (ROS 1 integer ids are converted
            with ``str``); ``""`` for a detection without results.
        track_ids: Track id of each detection (``Detection2D.id`` in vision_msgs 3.x/4.x, ``tracking_id``
            in 2.x); ``""`` where the layout has none (ROS 1 Noetic) or it is unset.
    """

    stamp_ns: int
    frame_id: str
    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    class_ids: list[str]
    track_ids: list[str] = field(default_factory=list)


def _stamp_ns(header: object) -> int:
    stamp = header.stamp  # type: ignore[attr-defined]
    if hasattr(stamp, "sec"):
        sec, nanosec = stamp.sec, stamp.nanosec
    else:  # ROS 1 style objects from other libraries (genpy, mcap_ros1): secs / nsecs
        sec, nanosec = stamp.secs, stamp.nsecs
    return int(sec) * 1_000_000_000 + int(nanosec)


def best_of(candidates: Sequence[tuple[str, float]]) -> tuple[str, float]:
    """The (class, score) of the best-scoring hypothesis (the first of equals); ``("", 1.0)`` for none."""
    best: tuple[str, float] | None = None
    for candidate in candidates:
        if best is None or candidate[1] > best[1]:
            best = candidate
    return best if best is not None else ("", 1.0)


def _best_result(results: Sequence[object]) -> tuple[str, float]:
    candidates = []
    for result in results:
        hypothesis = getattr(result, "hypothesis", None)
        if hypothesis is not None:  # vision_msgs 3.x / 4.x
            class_id, score = hypothesis.class_id, hypothesis.score
        else:  # ROS 1 (int64 id) and ROS 2 2.x (string id)
            class_id, score = result.id, result.score  # type: ignore[attr-defined]
        candidates.append((str(class_id), float(score)))
    return best_of(candidates)


def _center(bbox: object) -> tuple[float, float]:
    center = bbox.center  # type: ignore[attr-defined]
    position = getattr(center, "position", None)
    if position is not None:  # vision_msgs 4.x: vision_msgs/Pose2D
        return float(position.x), float(position.y)
    return float(center.x), float(center.y)  # geometry_msgs/Pose2D


def decode_detections(msg: object) -> DetectionsMessage:
    """Read a deserialised ``vision_msgs/msg/Detection2DArray`` of any released layout.

    Works by duck typing on the rosbags dataclasses (or any object with the same attributes) of ROS 2
    vision_msgs 4.x (``bbox.center.position.x``), 3.x and 2.x (``bbox.center.x``), and ROS 1 Noetic
    (``results[i].id`` an integer). Each detection takes its best-scoring hypothesis.

    Args:
        msg: The deserialised message.

    Returns:
        The stamp, frame id, boxes (xyxy), scores, class ids and track ids.

    Raises:
        MessageError: ``msg`` does not look like a ``Detection2DArray``.
    """
    try:
        header = msg.header  # type: ignore[attr-defined]
        detections = list(msg.detections)  # type: ignore[attr-defined]
        stamp_ns = _stamp_ns(header)
        frame_id = str(header.frame_id)
        centred = np.zeros((len(detections), 4), dtype=np.float64)
        scores = np.ones(len(detections), dtype=np.float64)
        class_ids: list[str] = []
        track_ids: list[str] = []
        for i, det in enumerate(detections):
            centred[i, :2] = _center(det.bbox)
            centred[i, 2:] = float(det.bbox.size_x), float(det.bbox.size_y)
            class_id, scores[i] = _best_result(list(det.results))
            class_ids.append(class_id)
            track_id = getattr(det, "id", None)
            if track_id is None:
                track_id = getattr(det, "tracking_id", "")
            track_ids.append(str(track_id))
        with np.errstate(invalid="ignore", over="ignore"):  # a NaN or Inf box is dropped later, and counted
            boxes = cxcywh_to_xyxy(centred)
    except (AttributeError, TypeError, ValueError) as err:
        kind = getattr(msg, "__msgtype__", type(msg).__name__)
        raise MessageError(f"not a vision_msgs/msg/Detection2DArray-like message ({kind}): {err}") from err
    return DetectionsMessage(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        boxes=boxes,
        scores=scores,
        class_ids=class_ids,
        track_ids=track_ids,
    )
