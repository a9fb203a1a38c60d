"""What a video file holds, read back with PyAV (FFmpeg's demuxer and decoder), and its MP4 atoms."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Probe:
    codec: str
    tag: str
    pix_fmt: str
    width: int
    height: int
    frames: list[NDArray[np.uint8]]


def probe(path: Path) -> Probe:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [np.asarray(f.to_ndarray(format="bgr24"), np.uint8) for f in container.decode(stream)]
        ctx = stream.codec_context
        return Probe(ctx.name, stream.codec_tag, str(ctx.pix_fmt), ctx.width, ctx.height, frames)


def top_atoms(path: Path) -> list[str]:
    """The MP4's top-level boxes in file order (``moov`` before ``mdat``: playable while downloading)."""
    data = path.read_bytes()
    names, at = [], 0
    while at + 8 <= len(data):
        size, name = struct.unpack(">I4s", data[at : at + 8])
        if size == 1:
            size = struct.unpack(">Q", data[at + 8 : at + 16])[0]
        names.append(name.decode("latin-1"))
        at += size if size else len(data)
    return names
