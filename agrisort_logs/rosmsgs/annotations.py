"""``foxglove_msgs/msg/ImageAnnotations``: the tracks drawn on top of the image, one colour per track."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError
from agrisort_logs.rosmsgs.building import as_boxes, as_vector, new_message, serialize, time_message
from agrisort_logs.rosmsgs.cdrwrite import annotations_cdr, fits
from agrisort_logs.rosmsgs.definitions import ANNOTATIONS_TYPE, check_version

__all__ = ["POINTS_LINE_LOOP", "TRACK_PALETTE", "encode_annotations", "track_color"]

POINTS_LINE_LOOP = 2
"""``foxglove_msgs/PointsAnnotation.LINE_LOOP``: closed polygon through the points."""

TRACK_PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
    (0.498, 0.498, 0.498),
)
"""RGB outline colours (0-1), indexed by ``track_id % len(TRACK_PALETTE)`` so a bunch keeps its colour."""

_THICKNESS_ACTIVE = 2.0
_THICKNESS_COASTING = 1.0
_OUTLINE_ALPHA_ACTIVE = 1.0
_OUTLINE_ALPHA_COASTING = 0.5
_FILL_ALPHA_ACTIVE = 0.15
_FONT_SIZE = 14.0
_TEXT_RGBA = (1.0, 1.0, 1.0, 1.0)
_BACKGROUND_ALPHA_ACTIVE = 0.6
_BACKGROUND_ALPHA_COASTING = 0.3


def track_color(track_id: int) -> tuple[float, float, float]:
    """Return the palette colour of a track.

    Args:
        track_id: Track id (any integer; negative ids wrap like Python's ``%``).

    Returns:
        The ``(r, g, b)`` colour in 0-1, the same for every frame of that track.
    """
    return TRACK_PALETTE[int(track_id) % len(TRACK_PALETTE)]


def _color(store: Typestore, rgb: tuple[float, float, float], alpha: float) -> Any:
    return new_message(store, "foxglove_msgs/msg/Color", r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def encode_annotations(
    store: Typestore,
    ros_version: int,
    stamp_ns: int,
    boxes: NDArray[Any],
    ids: NDArray[Any],
    coasting: NDArray[Any],
    scores: NDArray[Any],
    *,
    direct: bool | None = None,
) -> bytes:
    """Serialise one frame's tracks as a ``foxglove_msgs/msg/ImageAnnotations``.

    Each track becomes a ``LINE_LOOP`` ``PointsAnnotation`` through its four corners (top-left, top-right,
    bottom-right, bottom-left) in its palette colour (:func:`track_color`), and a ``TextAnnotation``
    ``"#<id>"`` at the box's top-left corner. Confirmed tracks are drawn with thickness 2, an opaque outline
    and a light fill; coasting tracks (predicted, not matched this frame) with thickness 1, a half-transparent
    outline, no fill, a fainter label background and the label ``"#<id> (coasting)"``. ``circles`` is empty.

    Args:
        store: Typestore from :func:`make_typestore` for ``ros_version``.
        ros_version: 2 for CDR bytes, 1 for ROS 1 bytes.
        stamp_ns: Timestamp of every annotation, in nanoseconds.
        boxes: ``(N, 4)`` boxes ``x1, y1, x2, y2`` in pixels.
        ids: ``(N,)`` integer track ids.
        coasting: ``(N,)`` booleans, true for tracks not matched in this frame.
        scores: ``(N,)`` track scores (not drawn; validated for length so callers pass aligned arrays).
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
    id_arr = as_vector(ids, n, "ids", np.int64)
    coast_arr = as_vector(coasting, n, "coasting", np.bool_)
    as_vector(scores, n, "scores", np.float64)

    if ros_version == 2 and (fits(store, ANNOTATIONS_TYPE) if direct is None else direct):
        return _annotations_cdr(stamp_ns, arr, id_arr, coast_arr)
    # one frame's annotations share their stamp, and tracks of one colour their colour messages
    stamp = time_message(store, stamp_ns)
    colours: dict[tuple[tuple[float, float, float], float], Any] = {}

    def colour(rgb: tuple[float, float, float], alpha: float) -> Any:
        key = (rgb, alpha)
        if key not in colours:
            colours[key] = _color(store, rgb, alpha)
        return colours[key]

    text_color = colour((_TEXT_RGBA[0], _TEXT_RGBA[1], _TEXT_RGBA[2]), _TEXT_RGBA[3])
    points: list[Any] = []
    labels: list[Any] = []
    for (x1, y1, x2, y2), track_id, is_coasting in zip(
        arr.tolist(), id_arr.tolist(), coast_arr.tolist(), strict=True
    ):
        rgb = track_color(track_id)
        corner_xy = ((x1, y1), (x2, y1), (x2, y2), (x1, y2))
        corners = [new_message(store, "foxglove_msgs/msg/Point2", x=x, y=y) for x, y in corner_xy]
        outline_alpha = _OUTLINE_ALPHA_COASTING if is_coasting else _OUTLINE_ALPHA_ACTIVE
        points.append(
            new_message(
                store,
                "foxglove_msgs/msg/PointsAnnotation",
                timestamp=stamp,
                type=POINTS_LINE_LOOP,
                points=corners,
                outline_color=colour(rgb, outline_alpha),
                outline_colors=[],
                fill_color=colour(rgb, 0.0 if is_coasting else _FILL_ALPHA_ACTIVE),
                thickness=_THICKNESS_COASTING if is_coasting else _THICKNESS_ACTIVE,
            )
        )
        labels.append(
            new_message(
                store,
                "foxglove_msgs/msg/TextAnnotation",
                timestamp=stamp,
                position=new_message(store, "foxglove_msgs/msg/Point2", x=x1, y=y1),
                text=f"#{track_id} (coasting)" if is_coasting else f"#{track_id}",
                font_size=_FONT_SIZE,
                text_color=text_color,
                background_color=colour(
                    rgb, _BACKGROUND_ALPHA_COASTING if is_coasting else _BACKGROUND_ALPHA_ACTIVE
                ),
            )
        )
    message = new_message(store, ANNOTATIONS_TYPE, circles=[], points=points, texts=labels)
    return serialize(store, message, ANNOTATIONS_TYPE, ros_version)


def _annotations_cdr(
    stamp_ns: int, boxes: NDArray[np.float64], ids: NDArray[np.int64], coasting: NDArray[np.bool_]
) -> bytes:
    """The same message as the rosbags path of :func:`encode_annotations` writes, packed directly."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise MessageError(f"negative timestamp {stamp_ns} ns")
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    tracks = []
    for box, track_id, is_coasting in zip(boxes.tolist(), ids.tolist(), coasting.tolist(), strict=True):
        r, g, b = track_color(track_id)
        if is_coasting:
            outline = (r, g, b, _OUTLINE_ALPHA_COASTING)
            fill, thickness = (r, g, b, 0.0), _THICKNESS_COASTING
            text, background = f"#{track_id} (coasting)", (r, g, b, _BACKGROUND_ALPHA_COASTING)
        else:
            outline = (r, g, b, _OUTLINE_ALPHA_ACTIVE)
            fill, thickness = (r, g, b, _FILL_ALPHA_ACTIVE), _THICKNESS_ACTIVE
            text, background = f"#{track_id}", (r, g, b, _BACKGROUND_ALPHA_ACTIVE)
        tracks.append((tuple(box), text, outline, fill, thickness, background))
    try:
        return annotations_cdr(sec, nanosec, tracks, _TEXT_RGBA, _FONT_SIZE, POINTS_LINE_LOOP)
    except struct.error as err:  # a stamp past 2038 (int32 seconds), as rosbags' serialiser refuses it
        raise MessageError(f"cannot serialise {ANNOTATIONS_TYPE}: {err}") from err
