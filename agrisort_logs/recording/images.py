"""Image messages: which topics carry camera images, and the image parts of a message of any image type.

Handles ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, mono16, Bayer and YUV 4:2:2),
``sensor_msgs/CompressedImage`` (jpeg and png, including image_transport's ``"rgb8; jpeg compressed bgr8"``
format strings) and Foxglove's ``RawImage`` and ``CompressedImage`` as ROS 2 messages, JSON or protobuf.
Depth images (16UC1, 32FC1, compressedDepth) are recognised, so that they are never taken for a camera, and
left alone. Decoding the pixels into a :class:`DecodedFrame` is
:mod:`agrisort_logs.recording.imagedecode`'s job.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import EncodingError, FrameError

__all__ = [
    "BAYER_TO_BGR",
    "COLOR",
    "DEPTH",
    "GREY",
    "IMAGE_TYPES",
    "DecodedFrame",
    "ImageKind",
    "ImageMessage",
    "image_kind",
    "image_message",
    "stamp_ns",
]

ImageKind = Literal["color", "grey", "depth"]
"""What an image stream shows: a colour camera, a grey camera, or depth (never tracked)."""

COLOR: Final = "color"
GREY: Final = "grey"
DEPTH: Final = "depth"
"""The :data:`ImageKind` values, for comparisons."""

RAW_TYPES = {"sensor_msgs/msg/Image", "foxglove_msgs/msg/RawImage", "foxglove.RawImage"}
COMPRESSED_TYPES = {
    "sensor_msgs/msg/CompressedImage",
    "foxglove_msgs/msg/CompressedImage",
    "foxglove.CompressedImage",
}
IMAGE_TYPES = RAW_TYPES | COMPRESSED_TYPES

_COLOR_ENCODINGS = {"rgb8", "bgr8", "rgba8", "bgra8", "yuv422", "uyvy", "yuyv", "yuv422_yuy2"}
BAYER_TO_BGR: Final = {
    "bayer_rggb8": cv2.COLOR_BayerRG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerBG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGB2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGR2BGR,
}
"""The raw Bayer encodings and the OpenCV conversion of each to BGR."""

_GREY_ENCODINGS = {"mono8", "8uc1", "mono16"}
_DEPTH_ENCODINGS = {"16uc1", "32fc1", "16sc1", "32sc1", "64fc1"}


def image_kind(encoding_or_format: str, compressed: bool) -> ImageKind | None:
    """Classify an image stream by its encoding (raw) or format string (compressed).

    Returns:
        ``"color"``, ``"grey"``, ``"depth"``, or None when the encoding is not one this tool knows.
    """
    f = encoding_or_format.strip().lower()
    if compressed:
        if "compresseddepth" in f or f.startswith(("16uc1", "32fc1")):
            return DEPTH
        first = f.split(";")[0].strip()
        if first in _GREY_ENCODINGS or first == "mono8":
            return GREY
        if any(k in f for k in ("jpeg", "jpg", "png")) or first in _COLOR_ENCODINGS or f == "":
            return COLOR
        return None
    if f in _DEPTH_ENCODINGS:
        return DEPTH
    if f in _GREY_ENCODINGS:
        return GREY
    if f in _COLOR_ENCODINGS or f in BAYER_TO_BGR:
        return COLOR
    return None


@dataclass(frozen=True)
class ImageMessage:
    """The parts of an image message that decoding needs, whatever its type and encoding.

    Attributes:
        compressed: True for CompressedImage types.
        encoding: Raw encoding (``rgb8``...) or compressed format string (``jpeg``...).
        data: The pixel data or the compressed bytes.
        width: Width in pixels (raw only; 0 for compressed).
        height: Height in pixels (raw only; 0 for compressed).
        step: Bytes per row (raw only).
        bigendian: Byte order of 16-bit raw data.
        stamp_ns: Header stamp in nanoseconds.
        frame_id: Header frame id.
    """

    compressed: bool
    encoding: str
    data: bytes | NDArray[np.uint8]
    width: int = 0
    height: int = 0
    step: int = 0
    bigendian: bool = False
    stamp_ns: int = 0
    frame_id: str = ""


def stamp_ns(obj: Any) -> int:
    """A ROS time (``sec``/``nanosec`` or ROS 1's ``nsec``; a JSON dict too) in nanoseconds; None is 0."""
    if obj is None:
        return 0
    if isinstance(obj, Mapping):
        sec = obj.get("sec", obj.get("seconds", 0))
        nsec = obj.get("nsec", obj.get("nanosec", obj.get("nanos", 0)))
        return int(sec) * 1_000_000_000 + int(nsec)
    sec = getattr(obj, "sec", 0)
    nsec = getattr(obj, "nanosec", getattr(obj, "nsec", 0))
    return int(sec) * 1_000_000_000 + int(nsec)


def _pb_fields(buf: bytes) -> dict[int, list[Any]]:
    """A minimal protobuf wire-format reader: field number -> values (varints, bytes, fixed ints)."""
    out: dict[int, list[Any]] = {}
    pos, n = 0, len(buf)
    while pos < n:
        key, pos = _varint(buf, pos)
        field, wire = key >> 3, key & 7
        value: Any
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            if pos + 8 > n:
                raise ValueError("truncated fixed64")
            value = struct.unpack_from("<Q", buf, pos)[0]
            pos += 8
        elif wire == 2:
            length, pos = _varint(buf, pos)
            if pos + length > n:
                raise ValueError("truncated length-delimited field")
            value = buf[pos : pos + length]
            pos += length
        elif wire == 5:
            if pos + 4 > n:
                raise ValueError("truncated fixed32")
            value = struct.unpack_from("<I", buf, pos)[0]
            pos += 4
        else:
            raise ValueError(f"unsupported wire type {wire}")
        out.setdefault(field, []).append(value)
    return out


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        if pos >= len(buf) or shift > 63:
            raise ValueError("bad varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


def _pb_image(msgtype: str, data: bytes) -> ImageMessage:
    f = _pb_fields(data)

    def one(k: int, default: Any) -> Any:
        return f.get(k, [default])[-1]

    ts = _pb_fields(one(1, b""))
    stamp = int(ts.get(1, [0])[-1]) * 1_000_000_000 + int(ts.get(2, [0])[-1])
    if msgtype == "foxglove.CompressedImage":
        return ImageMessage(
            True,
            bytes(one(3, b"")).decode(),
            bytes(one(2, b"")),
            stamp_ns=stamp,
            frame_id=bytes(one(4, b"")).decode(),
        )
    return ImageMessage(
        False,
        bytes(one(4, b"")).decode(),
        bytes(one(6, b"")),
        width=int(one(2, 0)),
        height=int(one(3, 0)),
        step=int(one(5, 0)),
        stamp_ns=stamp,
        frame_id=bytes(one(7, b"")).decode(),
    )


def image_message(msgtype: str, msg: Any, *, encoding: str = "cdr") -> ImageMessage:
    """Read the image parts of a deserialised image message.

    Args:
        msgtype: The message type (``sensor_msgs/msg/Image``, ``foxglove.CompressedImage``...).
        msg: The deserialised message (a rosbags object), a JSON dict, or raw protobuf bytes.
        encoding: The channel's message encoding (``cdr``, ``ros1``, ``json``, ``protobuf``).

    Raises:
        EncodingError: The type is not an image type.
        FrameError: The message is malformed.
    """
    if msgtype not in IMAGE_TYPES:
        raise EncodingError(f"{msgtype} is not an image message type")
    try:
        if encoding == "protobuf":
            if not isinstance(msg, bytes | bytearray | memoryview):
                raise FrameError("protobuf image message must be given as bytes")
            return _pb_image(msgtype, bytes(msg))
        if encoding == "json":
            if not isinstance(msg, Mapping):
                raise FrameError("JSON image message must be an object")
            stamp = stamp_ns(msg.get("timestamp", msg.get("header", {}).get("stamp")))
            data = base64.b64decode(msg.get("data", ""))
            if msgtype in COMPRESSED_TYPES:
                return ImageMessage(True, str(msg.get("format", "")), data, stamp_ns=stamp)
            return ImageMessage(
                False,
                str(msg.get("encoding", "")),
                data,
                int(msg.get("width", 0)),
                int(msg.get("height", 0)),
                int(msg.get("step", 0)),
                stamp_ns=stamp,
            )
        header = getattr(msg, "header", None)
        stamp = stamp_ns(
            getattr(header, "stamp", None) if header is not None else getattr(msg, "timestamp", None)
        )
        frame_id = str(
            getattr(header, "frame_id", "") if header is not None else getattr(msg, "frame_id", "")
        )
        data_attr = msg.data
        if msgtype in COMPRESSED_TYPES:
            return ImageMessage(True, str(msg.format), data_attr, stamp_ns=stamp, frame_id=frame_id)
        return ImageMessage(
            False,
            str(msg.encoding),
            data_attr,
            int(msg.width),
            int(msg.height),
            int(msg.step),
            bool(getattr(msg, "is_bigendian", False)),
            stamp,
            frame_id,
        )
    except (AttributeError, ValueError, TypeError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise FrameError(f"malformed {msgtype} message ({err})") from err


@dataclass(frozen=True)
class DecodedFrame:
    """A decoded frame for tracking.

    Attributes:
        image: Grey (H', W') or BGR (H', W', 3) uint8 image, possibly smaller than the source.
        width: The source image's full width in pixels (the boxes' pixels).
        height: The source image's full height in pixels.
    """

    image: NDArray[np.uint8]
    width: int
    height: int
