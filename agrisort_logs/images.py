"""Image messages: which topics carry camera images, and decoding them for tracking.

Handles ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, mono16, Bayer and YUV 4:2:2, with ``step``
padding and ``is_bigendian`` honoured), ``sensor_msgs/CompressedImage`` (jpeg and png, including
image_transport's ``"rgb8; jpeg compressed bgr8"`` format strings) and Foxglove's ``RawImage`` and
``CompressedImage`` as ROS 2 messages, JSON or protobuf. Depth images (16UC1, 32FC1, compressedDepth) are
recognised, so that they are never taken for a camera, and left alone.

Tracking needs the image only for camera-motion estimation, which works on a grey image about 640 pixels
wide; so JPEGs are decoded straight to grey at 1/2, 1/4 or 1/8 scale (libjpeg's DCT scaling, several times
faster than a full decode), and the full size is read from the JPEG header. Boxes stay in full-resolution
pixels.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import EncodingError, FrameError

__all__ = [
    "COLOR",
    "DEPTH",
    "GREY",
    "IMAGE_TYPES",
    "DecodedFrame",
    "ImageMessage",
    "compressed_size",
    "decode_image",
    "image_kind",
    "image_message",
    "jpeg_size",
    "reduction_for",
]

COLOR, GREY, DEPTH = "color", "grey", "depth"
RAW_TYPES = {"sensor_msgs/msg/Image", "foxglove_msgs/msg/RawImage", "foxglove.RawImage"}
COMPRESSED_TYPES = {
    "sensor_msgs/msg/CompressedImage",
    "foxglove_msgs/msg/CompressedImage",
    "foxglove.CompressedImage",
}
IMAGE_TYPES = RAW_TYPES | COMPRESSED_TYPES

_COLOR_ENCODINGS = {"rgb8", "bgr8", "rgba8", "bgra8", "yuv422", "uyvy", "yuyv", "yuv422_yuy2"}
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerRG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerBG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGB2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGR2BGR,
}
_GREY_ENCODINGS = {"mono8", "8uc1", "mono16"}
_DEPTH_ENCODINGS = {"16uc1", "32fc1", "16sc1", "32sc1", "64fc1"}


def image_kind(encoding_or_format: str, compressed: bool) -> str | None:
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
    if f in _COLOR_ENCODINGS or f in _BAYER:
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


def _stamp(obj: Any) -> int:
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
            stamp = _stamp(msg.get("timestamp", msg.get("header", {}).get("stamp")))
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
        stamp = _stamp(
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


def jpeg_size(data: bytes | NDArray[np.uint8]) -> tuple[int, int] | None:
    """(width, height) from a JPEG's start-of-frame marker, or None when it has none."""
    buf = bytes(data[:65536]) if not isinstance(data, bytes) else data
    n = len(buf)
    if n < 4 or buf[0] != 0xFF or buf[1] != 0xD8:
        return None
    pos = 2
    while pos + 4 <= n:
        if buf[pos] != 0xFF:
            return None
        marker = buf[pos + 1]
        if marker == 0xFF:
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack_from(">H", buf, pos + 2)
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if pos + 9 > n:
                return None
            h, w = struct.unpack_from(">HH", buf, pos + 5)
            return (int(w), int(h)) if w and h else None
        pos += 2 + length
    return None


def compressed_size(data: bytes | NDArray[np.uint8]) -> tuple[int, int] | None:
    """(width, height) of a JPEG or PNG from its header, or None when it is neither."""
    buf = data if isinstance(data, bytes) else bytes(data[:65536])
    return jpeg_size(buf) or _png_size(buf)


def _png_size(buf: bytes) -> tuple[int, int] | None:
    if len(buf) >= 24 and buf[:8] == b"\x89PNG\r\n\x1a\n" and buf[12:16] == b"IHDR":
        w, h = struct.unpack_from(">II", buf, 16)
        return int(w), int(h)
    return None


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


_REDUCED = {
    (2, True): cv2.IMREAD_REDUCED_GRAYSCALE_2,
    (4, True): cv2.IMREAD_REDUCED_GRAYSCALE_4,
    (8, True): cv2.IMREAD_REDUCED_GRAYSCALE_8,
    (2, False): cv2.IMREAD_REDUCED_COLOR_2,
    (4, False): cv2.IMREAD_REDUCED_COLOR_4,
    (8, False): cv2.IMREAD_REDUCED_COLOR_8,
}


def reduction_for(width: int, work_width: int) -> int:
    """The largest JPEG scale factor (1, 2, 4 or 8) that keeps the image at least ``work_width`` wide."""
    if work_width <= 0:
        return 1
    r = 1
    while r < 8 and width // (r * 2) >= work_width:
        r *= 2
    return r


def _decode_compressed(img: ImageMessage, grey: bool, reduce: int) -> DecodedFrame:
    buf = img.data if isinstance(img.data, bytes) else bytes(img.data)
    arr = np.frombuffer(buf, np.uint8)
    size = jpeg_size(buf)
    if size is None:
        size = _png_size(buf)
        reduce = 1  # only JPEG decodes faster at a reduced size
    if size is None:
        raise FrameError("not a JPEG or PNG image")
    if buf[:2] == b"\xff\xd8" and b"\xff\xd9" not in buf[-64:]:
        raise FrameError("JPEG data is cut short (no end-of-image marker)")
    flag = _REDUCED.get((reduce, grey)) if reduce > 1 else None
    if flag is None:
        flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    out = cv2.imdecode(arr, flag)
    if out is None:
        raise FrameError("the image data does not decode")
    return DecodedFrame(np.asarray(out, np.uint8), size[0], size[1])


def _decode_raw(img: ImageMessage, grey: bool) -> DecodedFrame:
    enc = img.encoding.lower()
    w, h = img.width, img.height
    if enc in ("rgb8", "bgr8"):
        ch, bpc = 3, 1
    elif enc in ("rgba8", "bgra8"):
        ch, bpc = 4, 1
    elif enc in ("mono8", "8uc1") or enc in _BAYER:
        ch, bpc = 1, 1
    elif enc == "mono16":
        ch, bpc = 1, 2
    elif enc in ("yuv422", "uyvy", "yuyv", "yuv422_yuy2"):
        ch, bpc = 2, 1
    else:
        raise EncodingError(f"raw image encoding {img.encoding!r} is not supported")
    row = w * ch * bpc
    step = img.step or row
    data = img.data if isinstance(img.data, np.ndarray) else np.frombuffer(img.data, np.uint8)
    if w <= 0 or h <= 0 or step < row or data.size < step * (h - 1) + row:
        raise FrameError(f"image data ({data.size} bytes) does not fit {w}x{h} {enc} with step {step}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row), strides=(step, 1))
    if bpc == 2:
        px = rows.view(">u2" if img.bigendian else "<u2").reshape(h, w)
        out = np.asarray(px >> 8, np.uint8)
    else:
        out = np.ascontiguousarray(rows).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc in _BAYER:
        out = np.asarray(cv2.cvtColor(out, _BAYER[enc]), np.uint8)
    elif ch == 2:
        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        out = np.asarray(cv2.cvtColor(out, code), np.uint8)
    elif ch == 3 or ch == 4:
        if grey:
            code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY, "rgba8": cv2.COLOR_RGBA2GRAY}.get(
                enc, cv2.COLOR_BGRA2GRAY
            )
            return DecodedFrame(np.asarray(cv2.cvtColor(out, code), np.uint8), w, h)
        code2 = {"rgb8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR}.get(enc)
        if code2 is not None:
            out = np.asarray(cv2.cvtColor(out, code2), np.uint8)
    if grey and out.ndim == 3:
        out = np.asarray(cv2.cvtColor(out, cv2.COLOR_BGR2GRAY), np.uint8)
    return DecodedFrame(out, w, h)


def decode_image(img: ImageMessage, *, grey: bool = True, reduce: int = 1) -> DecodedFrame:
    """Decode an image message.

    Args:
        img: The message's image parts (from :func:`image_message`).
        grey: Decode to grey (all that camera-motion estimation needs) instead of BGR.
        reduce: For JPEGs, decode at 1/reduce of the size (1, 2, 4 or 8); the returned width and height
            are still the full ones.

    Raises:
        EncodingError: The encoding is not one this tool decodes (a depth image, say).
        FrameError: The data is corrupt or does not match the header.
    """
    kind = image_kind(img.encoding, img.compressed)
    if kind == DEPTH:
        raise EncodingError(f"{img.encoding!r} is a depth image; pick a colour image topic")
    if kind is None:
        raise EncodingError(
            f"image {'format' if img.compressed else 'encoding'} {img.encoding!r} is not supported"
        )
    if img.compressed:
        return _decode_compressed(img, grey, reduce)
    return _decode_raw(img, grey)
