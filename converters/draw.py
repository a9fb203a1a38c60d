"""Drawing ``foxglove_msgs/ImageAnnotations`` onto a frame with OpenCV, as Foxglove's image panel shows them.

Points annotations (line loops, strips, lists, points) are drawn in their outline colour and thickness,
blended by its alpha, over their fill (a closed polygon's fill colour, blended by its alpha); texts are
drawn in their colour on a background box, the position being the text's bottom-left corner. The tracks'
annotations (:func:`agrisort_logs.rosmsgs.encode_annotations`) so look the same as in Foxglove: each box
in its track's colour with a light fill and a ``#id`` label, a coasting track thinner and half transparent
with ``#id (coasting)``.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["bgr_of", "draw_annotations"]

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_POINTS, _LINE_LOOP, _LINE_STRIP, _LINE_LIST = 1, 2, 3, 4


def bgr_of(color: Any) -> tuple[int, int, int]:
    """A ``foxglove_msgs/Color`` (r, g, b in 0-1) as an OpenCV BGR colour (0-255)."""
    b, g, r = (round(255 * min(max(float(c), 0.0), 1.0)) for c in (color.b, color.g, color.r))
    return b, g, r


def _alpha(color: Any) -> float:
    return min(max(float(color.a), 0.0), 1.0)


def _blend(img: NDArray[np.uint8], paint: Any, alpha: float, box: tuple[int, int, int, int]) -> None:
    """Paint with ``paint(canvas, offset)`` onto ``img`` in ``box`` (x1, y1, x2, y2), blended by ``alpha``."""
    h, w = img.shape[:2]
    x1, y1 = max(box[0], 0), max(box[1], 0)
    x2, y2 = min(box[2], w), min(box[3], h)
    if x2 <= x1 or y2 <= y1 or alpha <= 0:
        return
    roi = img[y1:y2, x1:x2]
    if alpha >= 1:
        paint(roi, (x1, y1))
        return
    layer = roi.copy()
    paint(layer, (x1, y1))
    roi[:] = cv2.addWeighted(layer, alpha, roi, 1 - alpha, 0)


def _points(img: NDArray[np.uint8], ann: Any, scale: float) -> None:
    pts = np.array([[float(p.x) * scale, float(p.y) * scale] for p in ann.points], np.float64).reshape(-1, 2)
    if len(pts) == 0 or not np.isfinite(pts).all():
        return
    thick = max(1, round(float(ann.thickness)))
    ipts = np.round(pts).astype(np.int32)
    pad = thick + 2
    box = (
        int(ipts[:, 0].min()) - pad,
        int(ipts[:, 1].min()) - pad,
        int(ipts[:, 0].max()) + pad + 1,
        int(ipts[:, 1].max()) + pad + 1,
    )
    kind = int(ann.type)
    fill = ann.fill_color
    if kind == _LINE_LOOP and len(ipts) >= 3 and _alpha(fill) > 0:
        _blend(
            img, lambda c, o: cv2.fillPoly(c, [ipts - np.array(o, np.int32)], bgr_of(fill)), _alpha(fill), box
        )
    color = bgr_of(ann.outline_color)

    def outline(canvas: NDArray[np.uint8], o: tuple[int, int]) -> None:
        local = ipts - np.array(o, np.int32)
        if kind == _POINTS:
            for x, y in local:
                cv2.circle(canvas, (int(x), int(y)), thick, color, -1, cv2.LINE_AA)
        elif kind == _LINE_LIST:
            for a, b in zip(local[0::2], local[1::2], strict=False):
                cv2.line(canvas, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), color, thick)
        else:
            cv2.polylines(canvas, [local], kind == _LINE_LOOP, color, thick)

    _blend(img, outline, _alpha(ann.outline_color), box)


def _text(img: NDArray[np.uint8], ann: Any, scale: float) -> None:
    text = str(ann.text)
    if not text:
        return
    height = max(6, round(float(ann.font_size)))
    font_scale = cv2.getFontScaleFromHeight(_FONT, height, 1)
    (tw, th), base = cv2.getTextSize(text, _FONT, font_scale, 1)
    pad = max(1, height // 5)
    x = round(float(ann.position.x) * scale)
    y = round(float(ann.position.y) * scale)
    if y - th - base - 2 * pad < 0:  # above the image: put it just inside the box instead
        y = th + base + 2 * pad
    bg = (x, y - th - base - 2 * pad, x + tw + 2 * pad, y)
    background = ann.background_color
    _blend(img, lambda c, o: c.__setitem__(slice(None), bgr_of(background)), _alpha(background), bg)

    def label(canvas: NDArray[np.uint8], o: tuple[int, int]) -> None:
        org = (x - o[0] + pad, y - o[1] - pad - base)
        cv2.putText(canvas, text, org, _FONT, font_scale, bgr_of(ann.text_color), 1, cv2.LINE_AA)

    _blend(img, label, _alpha(ann.text_color), (bg[0], bg[1], bg[2], bg[3] + base))


def _circle(img: NDArray[np.uint8], circle: Any, scale: float) -> None:
    cx, cy = round(float(circle.position.x) * scale), round(float(circle.position.y) * scale)
    r = max(1, round(float(circle.diameter) * scale / 2))
    thick = max(1, round(float(circle.thickness)))
    color = bgr_of(circle.outline_color)

    def paint(canvas: NDArray[np.uint8], o: tuple[int, int]) -> None:
        cv2.circle(canvas, (cx - o[0], cy - o[1]), r, color, thick)

    _blend(
        img,
        paint,
        _alpha(circle.outline_color),
        (cx - r - thick, cy - r - thick, cx + r + thick + 1, cy + r + thick + 1),
    )


def draw_annotations(img: NDArray[np.uint8], annotations: Any, scale: float = 1.0) -> None:
    """Draw one ``ImageAnnotations`` message onto a BGR frame, in place.

    Args:
        img: BGR uint8 (H, W, 3) frame.
        annotations: The deserialised message (``points``, ``texts``; ``circles`` are drawn as outlines).
        scale: Factor from the annotations' pixel coordinates to ``img``'s (a resized frame); line widths
            and text sizes stay in ``img``'s pixels, so that a small picture stays legible.
    """
    for circle in getattr(annotations, "circles", []):
        _circle(img, circle, scale)
    for ann in annotations.points:
        _points(img, ann, scale)
    for ann in annotations.texts:
        _text(img, ann, scale)
