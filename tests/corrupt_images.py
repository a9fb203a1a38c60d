"""Small real PNG and JPEG images, valid and corrupt, for the decoding tests."""

from __future__ import annotations

import struct

import cv2
import numpy as np


def png(h: int, w: int, seed: int) -> bytes:
    """A PNG of random colour pixels."""
    img = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    return bytes(cv2.imencode(".png", img)[1])


def bad_png_crc(data: bytes) -> bytes:
    """The PNG with its IDAT chunk's CRC flipped: libpng says ``IDAT: CRC error``."""
    b = bytearray(data)
    i = b.find(b"IDAT")
    (n,) = struct.unpack(">I", b[i - 4 : i])
    b[i + 4 + n] ^= 0xFF
    return bytes(b)
