"""A bunch box's distance from the depth image, and its size from the pinhole model.

Depth frames are decoded to float32 metres by :mod:`agrisort_logs.count.depthimage` (re-exported here);
:class:`DepthBuffer` pairs each colour frame with the depth frame of its stamp, :func:`box_depth_m` reads a
box's distance and :func:`box_size_cm` its size from the camera's :class:`Intrinsics`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.count.depthimage import DEPTH_ENCODINGS, decode_depth, decode_rvl
from agrisort_logs.count.errors import CameraInfoError

__all__ = [
    "DEPTH_ENCODINGS",
    "DepthBuffer",
    "Intrinsics",
    "box_depth_m",
    "box_size_cm",
    "decode_depth",
    "decode_rvl",
]


def _field(obj: Any, key: str, default: Any = None) -> Any:
    """A message field, from a rosbags object or a JSON dict; ``default`` when absent or ``obj`` is None."""
    if obj is None:
        return default
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


_MIN_FOCAL_PX, _MAX_FOCAL_PX = 1.0, 1e7  # a focal length in pixels outside these is no calibration


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera's intrinsics, in the pixels of an image ``width`` x ``height``.

    Attributes:
        fx: Focal length along x, pixels.
        fy: Focal length along y, pixels.
        cx: Principal point x, pixels.
        cy: Principal point y, pixels.
        width: The image width these apply to.
        height: The image height these apply to.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_camera_info(cls, msg: Any) -> Intrinsics:
        """Read a ``sensor_msgs/CameraInfo`` message (a rosbags ROS 1 or ROS 2 object, or a JSON dict).

        ROS 1 names the matrix ``K``, ROS 2 ``k``. A region of interest and binning are applied, so the
        intrinsics are those of the published image.

        Raises:
            CameraInfoError: The message has no 3x3 camera matrix, or a zero focal length (the camera is
                not calibrated), or no image size.
        """
        k = _field(msg, "k")
        if k is None:
            k = _field(msg, "K")
        roi = _field(msg, "roi")
        try:
            m = np.asarray(k, np.float64).reshape(-1)
            width, height = int(_field(msg, "width", 0)), int(_field(msg, "height", 0))
            bx = max(int(_field(msg, "binning_x", 0) or 1), 1)
            by = max(int(_field(msg, "binning_y", 0) or 1), 1)
            x0, y0 = int(_field(roi, "x_offset", 0)), int(_field(roi, "y_offset", 0))
            rw, rh = int(_field(roi, "width", 0)), int(_field(roi, "height", 0))
        except (TypeError, ValueError) as err:
            raise CameraInfoError(f"camera info is malformed ({err}); check the camera info topic") from err
        if m.size != 9:
            raise CameraInfoError(f"camera info has no 3x3 camera matrix (K/k has {m.size} values)")
        if not (
            np.isfinite(m).all()
            and _MIN_FOCAL_PX <= m[0] <= _MAX_FOCAL_PX
            and _MIN_FOCAL_PX <= m[4] <= _MAX_FOCAL_PX
        ):
            raise CameraInfoError(
                f"camera info has focal lengths fx={m[0]:g}, fy={m[4]:g}: the camera is not calibrated; "
                "record a calibrated camera info topic, or name one with --camera-info-topic"
            )
        if width <= 0 or height <= 0 or width // bx < 1 or height // by < 1:
            raise CameraInfoError(f"camera info has no image size ({width}x{height}, binning {bx}x{by})")
        if rw > 0 and rh > 0:
            width, height = rw, rh
        return cls(
            float(m[0]) / bx,
            float(m[4]) / by,
            (float(m[2]) - x0) / bx,
            (float(m[5]) - y0) / by,
            width // bx,
            height // by,
        )

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera's intrinsics for the image resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)


def box_depth_m(
    depth: NDArray[np.floating[Any]],
    box_xyxy: Sequence[float],
    inner: float = 0.5,
    *,
    image_size: tuple[int, int] | None = None,
    min_valid: int = 9,
    min_fraction: float = 0.2,
) -> float | None:
    """The median depth of a box's centre: a bunch's distance from the camera.

    A bunch is not a rectangle: the box's centre is grapes, its corners often leaves or the row behind.
    So only the central ``inner`` fraction of the box's width and height is looked at.

    Args:
        depth: Depth in metres (H x W), NaN, 0 or negative where there is none.
        box_xyxy: The box (x1, y1, x2, y2) in the pixels of the image it was detected in.
        inner: The fraction of the box's width and height, about its centre, that is used (0 < inner <= 1).
        image_size: (width, height) of the detection image when the depth image is of another size; the
            box is scaled by the ratio. None: the same size as ``depth``.
        min_valid: The fewest pixels with depth for a distance.
        min_fraction: The smallest fraction of the centre's pixels with depth for a distance.

    Returns:
        The median depth in metres, or None when too few pixels have depth or the box is empty or off
        the image.

    Raises:
        ValueError: ``inner`` is not in (0, 1], or ``depth`` is not two-dimensional.
    """
    if not 0 < inner <= 1:
        raise ValueError(f"inner must be in (0, 1], not {inner}")
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D array, not of shape {depth.shape}")
    h, w = depth.shape
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or x2 <= x1 or y2 <= y1:
        return None
    sx, sy = (w / image_size[0], h / image_size[1]) if image_size is not None else (1.0, 1.0)
    cx, cy = (x1 + x2) / 2 * sx, (y1 + y2) / 2 * sy
    hw, hh = (x2 - x1) * inner * sx / 2, (y2 - y1) * inner * sy / 2
    c0, c1 = math.floor(cx - hw + 0.5), math.floor(cx + hw + 0.5)
    r0, r1 = math.floor(cy - hh + 0.5), math.floor(cy + hh + 0.5)
    c1, r1 = max(c1, c0 + 1), max(r1, r0 + 1)  # at least the pixel at the centre
    c0, c1, r0, r1 = max(c0, 0), min(c1, w), max(r0, 0), min(r1, h)
    if c1 <= c0 or r1 <= r0:
        return None
    region = np.asarray(depth[r0:r1, c0:c1], np.float64)
    valid = region[np.isfinite(region) & (region > 0)]
    if valid.size < max(min_valid, math.ceil(min_fraction * region.size)):
        return None
    return float(np.median(valid))


def box_size_cm(box_xyxy: Sequence[float], depth_m: float, intr: Intrinsics) -> tuple[float, float]:
    """A box's real width and height at a distance, by the pinhole model (``w_px * depth / fx``).

    Args:
        box_xyxy: The box (x1, y1, x2, y2) in the pixels of the image ``intr`` describes (use
            :meth:`Intrinsics.scaled` when the detection image is of another size).
        depth_m: The box's distance in metres (from :func:`box_depth_m`).
        intr: The camera's intrinsics.

    Returns:
        (width_cm, height_cm).

    Raises:
        ValueError: ``depth_m`` is not a positive finite number.
    """
    if not (math.isfinite(depth_m) and depth_m > 0):
        raise ValueError(f"depth_m must be positive and finite, not {depth_m}")
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    return (x2 - x1) * depth_m / intr.fx * 100.0, (y2 - y1) * depth_m / intr.fy * 100.0


class DepthBuffer:
    """The latest decoded depth frames by stamp, to pair each colour frame with its depth frame.

    Frames may be added out of order; when more than ``max_frames`` are kept, the one with the oldest
    stamp goes. A frame added with a stamp already held replaces it.
    """

    def __init__(self, max_frames: int = 8) -> None:
        """Keep at most ``max_frames`` frames (at least 1).

        Raises:
            ValueError: ``max_frames`` is below 1.
        """
        if max_frames < 1:
            raise ValueError(f"max_frames must be at least 1, not {max_frames}")
        self._max = max_frames
        self._stamps: list[int] = []
        self._frames: list[NDArray[np.float32]] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, depth: NDArray[np.float32]) -> None:
        """Keep a decoded depth frame (from :func:`decode_depth`) under its header stamp."""
        i = bisect.bisect_left(self._stamps, stamp_ns)
        if i < len(self._stamps) and self._stamps[i] == stamp_ns:
            self._frames[i] = depth
            return
        self._stamps.insert(i, stamp_ns)
        self._frames.insert(i, depth)
        if len(self._stamps) > self._max:
            del self._stamps[0], self._frames[0]

    def nearest(self, stamp_ns: int, tolerance_ns: int) -> NDArray[np.float32] | None:
        """The frame whose stamp is nearest ``stamp_ns``, if within ``tolerance_ns`` (the earlier on a tie).

        Returns:
            The depth frame, or None when no frame is held within the tolerance.
        """
        i = bisect.bisect_left(self._stamps, stamp_ns)
        best: int | None = None
        for j in (i - 1, i):
            if 0 <= j < len(self._stamps):
                gap = abs(self._stamps[j] - stamp_ns)
                if gap <= tolerance_ns and (best is None or gap < abs(self._stamps[best] - stamp_ns)):
                    best = j
        return None if best is None else self._frames[best]
