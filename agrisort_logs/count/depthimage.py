"""Depth images decoded to metres (the rest of the depth stage: :mod:`agrisort_logs.count.depth`).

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

import math
import struct
from typing import Any, Final

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.count.errors import DepthEncodingError, DepthFrameError
from agrisort_logs.recording.imagedecode import _CAPTURE
from agrisort_logs.recording.images import ImageMessage

__all__ = ["DEPTH_ENCODINGS", "decode_depth", "decode_rvl"]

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
