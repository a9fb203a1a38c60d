"""Decoding image messages for tracking.

Raw images are read with their ``step`` padding and ``is_bigendian`` honoured; Bayer and YUV 4:2:2 are
converted to BGR. Tracking needs the image only for camera-motion estimation, which works on a grey image
about 640 pixels wide; so JPEGs are decoded straight to grey at 1/2, 1/4 or 1/8 scale (libjpeg's DCT
scaling, several times faster than a full decode), and the full size is read from the JPEG header. Boxes
stay in full-resolution pixels.

libjpeg carries on through corrupt data with a warning on stderr (``Corrupt JPEG data: ...``, ``Premature
end of JPEG file``) and OpenCV returns the partly grey image; for us those warnings are errors. So every
compressed image is decoded with file descriptor 2 pointed at a private temporary file
(:func:`decode_encoded`): a libjpeg complaint makes the frame a :class:`FrameError`, and neither libjpeg's
nor OpenCV's own lines reach the user's terminal. Anything else written to stderr meanwhile (a warning
logged by another thread) is passed on to the real stderr afterwards.
"""

from __future__ import annotations

import atexit
import os
import re
import struct
import tempfile
from typing import IO, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import EncodingError, FrameError
from agrisort_logs.recording.images import BAYER_TO_BGR, DEPTH, DecodedFrame, ImageMessage, image_kind
from agrisort_logs.stderr import STDERR_LOCK

__all__ = ["compressed_size", "decode_encoded", "decode_image", "flush_stderr", "jpeg_size", "reduction_for"]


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
    size = jpeg_size(buf)
    if size is None:
        size = _png_size(buf)
        reduce = 1  # only JPEG decodes faster at a reduced size
    if size is None:
        raise FrameError("not a JPEG or PNG image")
    flag = _REDUCED.get((reduce, grey)) if reduce > 1 else None
    if flag is None:
        flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    return DecodedFrame(decode_encoded(buf, flag), size[0], size[1])


# What libjpeg (its warnings, JWRN_* in jerror.h), libpng and OpenCV's logger write to stderr while
# decoding. libjpeg prints only its first warning of an image. Each is a whole line of its own (after a
# line end or at the start of what was read, and up to the next line end): another thread's line that
# quotes one (the warning that an earlier frame was skipped, "... corrupt (libpng error: ...)") is not
# this decode's complaint, and is passed on whole.
_DECODER_LINE = re.compile(
    rb"(?<![^\r\n])"
    rb"(Corrupt JPEG data: [^\r\n]*|Premature end of JPEG file|Invalid SOS parameters for sequential JPEG"
    rb"|Inconsistent progression sequence [^\r\n]*|Application transferred too many scanlines"
    rb"|Warning: unknown JFIF revision number [^\r\n]*|Unknown Adobe color transform code [^\r\n]*"
    rb"|libpng (?:warning|error): [^\r\n]*|\[ ?(?:VERBOSE|DEBUG|INFO|WARN|ERROR|FATAL)[:\]][^\r\n]*)"
    rb"(?:\r?\n|\r|\Z)"
)
# Of those, the ones that do not mean the pixels are wrong.
_HARMLESS = (b"Warning: unknown JFIF", b"Unknown Adobe", b"libpng warning", b"[")


_SINK_LIMIT = 1 << 20
"""Bytes of captured output after which the temporary file is emptied."""


class _StderrCapture:
    """Points file descriptor 2 at a private temporary file while a C decoder runs.

    One decode at a time (a lock): fd 2 belongs to the whole process. The file is read from where the
    last read stopped and emptied only now and then, so that a write another thread began just before
    fd 2 was given back, and that lands after the read, is passed on with the next decode's.
    """

    def __init__(self) -> None:
        self._lock = STDERR_LOCK  # the log handler's too: no warning lands in the capture
        self._sink: IO[bytes] | None = None
        self._pid = 0
        self._read = 0  # bytes of the file already read

    def _sink_fd(self) -> int:
        if self._sink is None or self._pid != os.getpid():  # a forked child gets its own file
            self._sink = tempfile.TemporaryFile(prefix="agrisort-stderr-")  # noqa: SIM115 (kept open)
            self._pid, self._read = os.getpid(), 0
        return self._sink.fileno()

    def _new_output(self, sink: int, final: bool = False) -> bytes:
        r"""What was written to the file since the last call, in whole lines.

        Another thread's write that began while fd 2 pointed here may still be landing (a write that
        crosses a page boundary lands a page at a time): a last line without its end (``\n`` or ``\r``)
        is left in the file for the next call, unless it is a whole decoder line or ``final``.
        """
        size = os.fstat(sink).st_size
        if size <= self._read:
            return b""
        chunks = []
        start = self._read
        while self._read < size:
            chunk = os.pread(sink, size - self._read, self._read)
            if not chunk:
                break
            chunks.append(chunk)
            self._read += len(chunk)
        data = b"".join(chunks)
        if not final:
            cut = max(data.rfind(b"\n"), data.rfind(b"\r")) + 1
            tail = data[cut:]
            if tail and not _DECODER_LINE.fullmatch(tail):
                data = data[:cut]
                self._read = start + cut
        if self._read > _SINK_LIMIT and self._read == size:
            os.ftruncate(sink, 0)
            os.lseek(sink, 0, os.SEEK_SET)
            self._read = 0
        return data

    def imdecode(self, arr: NDArray[np.uint8], flag: int) -> tuple[NDArray[Any] | None, str]:
        """``cv2.imdecode`` with stderr captured: the image (None if it fails) and libjpeg's complaint."""
        with self._lock:
            try:
                sink = self._sink_fd()
                saved = os.dup(2)
            except OSError:  # no stderr to capture (closed), or no temporary file: decode as is
                return cv2.imdecode(arr, flag), ""
            try:
                os.dup2(sink, 2)
                out = cv2.imdecode(arr, flag)
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            text = self._new_output(sink)
        if not text:
            return out, ""
        complaint = ""
        for m in _DECODER_LINE.finditer(text):
            line = m.group(1)
            if not complaint and not line.startswith(_HARMLESS):
                complaint = line.decode("utf-8", "replace")
        _write_stderr(_DECODER_LINE.sub(b"", text))
        return out, complaint

    def flush(self) -> None:
        """Pass on what other threads wrote during the last decode and that landed after it was read."""
        with self._lock:
            if self._sink is None or self._pid != os.getpid():
                return
            text = self._new_output(self._sink.fileno(), final=True)
        if text:
            _write_stderr(_DECODER_LINE.sub(b"", text))


def _write_stderr(data: bytes) -> None:
    """Write what others wrote to stderr during a decode to the real stderr."""
    while data:
        try:
            n = os.write(2, data)
        except OSError:
            return
        data = data[n:]


_CAPTURE = _StderrCapture()
"""The one capture of the process: file descriptor 2 is the whole process's, so its lock must be too."""
atexit.register(_CAPTURE.flush)


def flush_stderr() -> None:
    """Pass on any line another thread wrote to stderr while the last image was being decoded.

    Such a line normally goes out with the next decode's; the pipelines call this when their last frame
    is decoded, and it runs at exit too.
    """
    _CAPTURE.flush()


def decode_encoded(data: bytes, flag: int) -> NDArray[np.uint8]:
    """Decode an encoded image (a JPEG or PNG file's bytes) with ``cv2.imdecode``, strictly.

    Unlike ``cv2.imdecode`` alone, a JPEG that libjpeg finds corrupt or cut short is an error, not a
    partly grey image, and nothing is printed to stderr. Thread-safe; decodes run one at a time.

    Args:
        data: The encoded image.
        flag: ``cv2.IMREAD_*`` flag (colour, grey, or a reduced-size grey or colour decode).

    Returns:
        The decoded image.

    Raises:
        FrameError: The data does not decode, or libjpeg reports it corrupt (``Corrupt JPEG data: ...``)
            or cut short.
    """
    if data[:2] == b"\xff\xd8" and b"\xff\xd9" not in data[-64:]:
        raise FrameError("JPEG data is cut short (no end-of-image marker)")
    out, complaint = _CAPTURE.imdecode(np.frombuffer(data, np.uint8), flag)
    if complaint:
        raise FrameError(f"the image data is corrupt ({complaint})")
    if out is None:
        raise FrameError("the image data does not decode")
    return np.asarray(out, np.uint8)


_TO_GREY = {
    "rgb8": cv2.COLOR_RGB2GRAY,
    "bgr8": cv2.COLOR_BGR2GRAY,
    "rgba8": cv2.COLOR_RGBA2GRAY,
    "bgra8": cv2.COLOR_BGRA2GRAY,
}


def _decode_raw(img: ImageMessage, grey: bool) -> DecodedFrame:
    enc = img.encoding.lower()
    w, h = img.width, img.height
    if enc in ("rgb8", "bgr8"):
        ch, bpc = 3, 1
    elif enc in ("rgba8", "bgra8"):
        ch, bpc = 4, 1
    elif enc in ("mono8", "8uc1") or enc in BAYER_TO_BGR:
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
    if grey and ch in (3, 4) and enc in _TO_GREY:
        # straight from the message's bytes (rows padded to ``step`` or not): no full-size colour copy
        pixels = np.lib.stride_tricks.as_strided(data, shape=(h, w, ch), strides=(step, ch, 1))
        return DecodedFrame(np.asarray(cv2.cvtColor(pixels, _TO_GREY[enc]), np.uint8), w, h)
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row), strides=(step, 1))
    if bpc == 2:
        px = rows.view(">u2" if img.bigendian else "<u2").reshape(h, w)
        out = np.asarray(px >> 8, np.uint8)
    else:
        out = np.ascontiguousarray(rows).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc in BAYER_TO_BGR:
        out = np.asarray(cv2.cvtColor(out, BAYER_TO_BGR[enc]), np.uint8)
    elif ch == 2:
        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        out = np.asarray(cv2.cvtColor(out, code), np.uint8)
    elif ch == 3 or ch == 4:  # in colour (grey was taken above)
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
