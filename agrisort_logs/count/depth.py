"""Depth images: decoding them to metres, a bunch box's distance, and its size from the pinhole model.

Decodes ``sensor_msgs/Image`` depth (``16UC1`` millimetres, 0 = no depth; ``32FC1`` metres, NaN, inf and
0 = no depth) with ``step`` and ``is_bigendian`` honoured, and ``sensor_msgs/CompressedImage`` depth:

* compressed_depth_image_transport's ``"16UC1; compressedDepth png"``, ``"32FC1; compressedDepth png"``,
  the older ``"…; compressedDepth"`` (PNG) and ``"…; compressedDepth rvl"``. The data is a 12-byte
  ``ConfigHeader`` (int32 format, float32 ``depthParam[2]``, little-endian) and then a 16-bit PNG, or for
  RVL the image's uint32 cols and rows and the RVL stream. For 16UC1 the 16-bit values are millimetres;
  for 32FC1 they are quantised inverse depth, and ``depth = depthParam[0] / (value - depthParam[1])``
  with 0 meaning no depth (``decodeCompressedDepthImage`` in the package's ``codec.cpp``).
* compressed_image_transport's ``"16UC1; png compressed"``: a plain 16-bit PNG of millimetres.

Every decoded image is float32 metres, height x width, NaN where there is no depth. The message's parts
come from :func:`agrisort_logs.recording.images.image_message`, which reads ROS 1 and ROS 2 rosbags
objects, JSON and protobuf alike.
"""

from __future__ import annotations

import bisect
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.count.errors import CameraInfoError, DepthEncodingError, DepthFrameError
from agrisort_logs.recording.imagedecode import _CAPTURE
from agrisort_logs.recording.images import ImageMessage

__all__ = [
    "DEPTH_ENCODINGS",
    "DepthBuffer",
    "Intrinsics",
    "box_depth_m",
    "box_size_cm",
    "decode_depth",
    "decode_rvl",
]

DEPTH_ENCODINGS: Final = (
    "16UC1",
    "32FC1",
    "16UC1; compressedDepth png",
    "32FC1; compressedDepth png",
    "16UC1; compressedDepth rvl",
    "32FC1; compressedDepth rvl",
    "16UC1; png compressed",
)
"""The depth encodings and compressed formats :func:`decode_depth` reads."""

_SUPPORTED = ", ".join(DEPTH_ENCODINGS)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_HEADER = struct.Struct("<iff")  # compressed_depth_image_transport's ConfigHeader
_MAX_PIXELS = 1 << 26  # an RVL image said to be larger than this is corrupt


def _unsupported(what: str, value: str) -> DepthEncodingError:
    return DepthEncodingError(
        f"depth {what} {value!r} is not supported (supported: {_SUPPORTED}); "
        "pick a depth topic in one of them"
    )


def decode_depth(img: ImageMessage) -> NDArray[np.float32]:
    """Decode a depth image message to metres.

    Args:
        img: The message's image parts, from :func:`agrisort_logs.recording.images.image_message`.

    Returns:
        A new float32 array, height x width, in metres; NaN where the sensor gave no depth.

    Raises:
        DepthEncodingError: The encoding or compressed format is not a depth one this tool reads.
        DepthFrameError: The data is corrupt or does not match the message's header.
    """
    if img.compressed:
        return _decode_compressed(img.encoding, _as_bytes(img.data))
    enc = img.encoding.strip().upper()
    if enc not in ("16UC1", "32FC1"):
        raise _unsupported("encoding", img.encoding)
    w, h = img.width, img.height
    size = 2 if enc == "16UC1" else 4
    row = w * size
    step = img.step or row
    data = img.data if isinstance(img.data, np.ndarray) else np.frombuffer(img.data, np.uint8)
    data = np.ascontiguousarray(data, np.uint8).reshape(-1)
    if w <= 0 or h <= 0 or step < row or data.size < step * (h - 1) + row:
        raise DepthFrameError(f"depth data ({data.size} bytes) does not fit {w}x{h} {enc} with step {step}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row), strides=(step, 1))
    order = ">" if img.bigendian else "<"
    if enc == "16UC1":
        return _millimetres(np.ascontiguousarray(rows).view(f"{order}u2").reshape(h, w))
    metres = np.ascontiguousarray(rows).view(f"{order}f4").reshape(h, w).astype(np.float32)
    metres[~(np.isfinite(metres) & (metres > 0))] = np.nan
    return metres


def _as_bytes(data: bytes | NDArray[np.uint8]) -> bytes:
    return data if isinstance(data, bytes) else np.ascontiguousarray(data, np.uint8).tobytes()


def _millimetres(mm: NDArray[Any]) -> NDArray[np.float32]:
    out = mm.astype(np.float32) * np.float32(0.001)
    out[mm == 0] = np.nan
    return out


def _decode_compressed(fmt: str, data: bytes) -> NDArray[np.float32]:
    parts = [p.strip() for p in fmt.split(";")]
    enc = parts[0].upper()
    rest = " ".join(parts[1:]).lower()
    if "compresseddepth" not in rest:
        if enc == "16UC1" and "png" in rest and "jpeg" not in rest:  # compressed_image_transport
            return _millimetres(_png16(data, fmt))
        raise _unsupported("format", fmt)
    if enc not in ("16UC1", "32FC1"):
        raise _unsupported("format", fmt)
    method = rest.split("compresseddepth", 1)[1].split()
    if method and method[0] not in ("png", "rvl"):
        raise _unsupported("format", fmt)
    if len(data) <= _HEADER.size:
        raise DepthFrameError(f"{fmt!r} data ({len(data)} bytes) is shorter than its 12-byte header")
    _, quant_a, quant_b = _HEADER.unpack_from(data)
    payload = data[_HEADER.size :]
    values = _rvl_image(payload, fmt) if method and method[0] == "rvl" else _png16(payload, fmt)
    if enc == "16UC1":
        return _millimetres(values)
    if not (math.isfinite(quant_a) and math.isfinite(quant_b)) or quant_a == 0:
        raise DepthFrameError(f"{fmt!r} header has no valid depth quantisation ({quant_a}, {quant_b})")
    with np.errstate(divide="ignore", invalid="ignore"):
        metres = np.float32(quant_a) / (values.astype(np.float32) - np.float32(quant_b))
    metres[(values == 0) | ~np.isfinite(metres) | (metres <= 0)] = np.nan
    return metres.astype(np.float32, copy=False)


def _png16(data: bytes, fmt: str) -> NDArray[np.uint16]:
    if data[:8] != _PNG_SIGNATURE:
        raise DepthFrameError(f"{fmt!r} data is not a PNG image")
    out, complaint = _CAPTURE.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if complaint:
        raise DepthFrameError(f"{fmt!r} PNG is corrupt ({complaint})")
    if out is None:
        raise DepthFrameError(f"{fmt!r} PNG does not decode")
    if out.dtype != np.uint16 or out.ndim != 2:
        raise DepthFrameError(f"{fmt!r} PNG is {out.dtype} with shape {out.shape}, not one 16-bit channel")
    return np.asarray(out, np.uint16)


def _rvl_image(payload: bytes, fmt: str) -> NDArray[np.uint16]:
    """Decode compressed_depth_image_transport's RVL data: uint32 cols, uint32 rows, then the stream."""
    if len(payload) < 8:
        raise DepthFrameError(f"{fmt!r} data is too short for its image size")
    cols, rows = struct.unpack_from("<II", payload)
    if cols == 0 or rows == 0 or cols * rows > _MAX_PIXELS:
        raise DepthFrameError(f"{fmt!r} data gives an impossible image size {cols}x{rows}")
    try:
        return decode_rvl(payload[8:], cols * rows).reshape(rows, cols)
    except ValueError as err:
        raise DepthFrameError(f"{fmt!r} RVL stream is corrupt ({err})") from err


def decode_rvl(stream: bytes, pixels: int) -> NDArray[np.uint16]:
    """Decode an RVL stream (Wilson's run-length variable-length coding of 16-bit depth) of ``pixels``.

    The stream is 32-bit little-endian words of eight 4-bit nibbles, the most significant nibble first;
    a value is 3 bits per nibble, least significant first, with the nibble's high bit set while more
    follow. Values alternate: a count of zeros, a count of non-zeros, then that many zigzag-coded
    deltas from the previous non-zero pixel. Vectorised but for one Python step per run of non-zeros.

    Raises:
        ValueError: The stream ends early, overruns the image, or holds a value over 32 bits.
    """
    words = np.frombuffer(stream[: len(stream) // 4 * 4], "<u4")
    shifts = np.arange(28, -1, -4, dtype=np.uint32)
    nibbles = ((words[:, None] >> shifts) & 0xF).astype(np.int64).reshape(-1)
    ends = np.flatnonzero((nibbles & 8) == 0)
    if ends.size == 0:
        raise ValueError("no values")
    starts = np.concatenate(([0], ends[:-1] + 1))
    lengths = ends - starts + 1
    if int(lengths.max()) > 11:
        raise ValueError("a value runs over 32 bits")
    position = np.arange(int(ends[-1]) + 1) - np.repeat(starts, lengths)
    coded_all = np.add.reduceat((nibbles[: ends[-1] + 1] & 7) << (3 * position), starts)
    values = coded_all.tolist()
    n = len(values)
    runs: list[int] = []  # zeros, nonzeros, index of the first delta: three per run
    filled = i = 0
    while filled < pixels:
        if i >= n:
            raise ValueError(f"the stream ends after {filled} of {pixels} pixels")
        zeros = values[i]
        nonzeros = values[i + 1] if i + 1 < n else 0
        filled += zeros + nonzeros
        runs += (zeros, nonzeros, i + 2)
        i += 2 + nonzeros
    if filled > pixels:
        raise ValueError(f"the stream holds {filled} pixels, more than {pixels}")
    if i > n and runs[-2] > 0:
        raise ValueError("the stream ends inside a run of non-zeros")
    table = np.asarray(runs, np.int64).reshape(-1, 3)
    counts = table[:, 1]
    total = int(counts.sum())
    first = np.repeat(table[:, 2] - (np.cumsum(counts) - counts), counts) + np.arange(total)
    coded = coded_all[first]
    current = np.cumsum((coded >> 1) ^ -(coded & 1)) & 0xFFFF
    out = np.zeros(pixels, np.uint16)
    out[np.repeat(np.tile([False, True], len(table)), table[:, :2].reshape(-1))] = current
    return out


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
