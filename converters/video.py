"""A video file that browsers, Slack and phones play: H.264 (yuv420p) in MP4 with its index first.

Written with PyAV, whose wheels bundle FFmpeg with the libx264 encoder (OpenCV's wheels have no H.264
encoder: their ``VideoWriter`` writes MPEG-4 Part 2, ``mp4v``, which Chromium refuses). An MP4 or MOV
gets ``movflags=+faststart``: the ``moov`` atom before the media data, so that playback starts before the
whole file has arrived. A ``.webm`` (which cannot hold H.264) gets VP9.
"""

from __future__ import annotations

import contextlib
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import av
import cv2
import numpy as np
from av.video.stream import VideoStream
from numpy.typing import NDArray

from converters.errors import VideoError

__all__ = ["VideoWriter"]

# container format and codec by file suffix (FFmpeg would take a .m4v for a raw MPEG-4 Part 2 stream)
_FORMATS = {
    ".mp4": ("mp4", "libx264"),
    ".m4v": ("mp4", "libx264"),
    ".mov": ("mov", "libx264"),
    ".mkv": ("matroska", "libx264"),
    ".avi": ("avi", "libx264"),
    ".webm": ("webm", "libvpx-vp9"),
}
_FASTSTART = {"mp4", "mov"}
_CRF = "23"  # libx264's default quality; VP9 gets the same number on its own scale


class VideoWriter:
    """Writes BGR frames (OpenCV's layout) of one size to a video file, like ``cv2.VideoWriter``.

    Frames with an odd width or height are padded by one edge pixel: yuv420p needs even sizes.

    Example::

        with VideoWriter(Path("tracks.mp4"), 15.0, (640, 480)) as video:
            for image in images:
                video.write(image)

    Args:
        path: The file to write (its suffix picks the container: .mp4 .m4v .mov .mkv .avi .webm).
        fps: Frames per second.
        size: ``(width, height)`` of every frame.

    Raises:
        VideoError: The suffix is not a video's, or FFmpeg cannot open the file or the encoder.
    """

    def __init__(self, path: Path, fps: float, size: tuple[int, int]) -> None:
        if path.suffix.lower() not in _FORMATS:
            raise VideoError(f"{path}: give the video a .mp4 name (or {', '.join(sorted(_FORMATS))})")
        container_format, codec = _FORMATS[path.suffix.lower()]
        self.path = path
        self.size = size
        self.frames = 0
        self._rate = Fraction(fps).limit_denominator(1001)
        even = (size[0] + size[0] % 2, size[1] + size[1] % 2)
        options = {"movflags": "+faststart"} if container_format in _FASTSTART else {}
        try:
            path.open("wb").close()  # FFmpeg would only find out at the first frame
            self._container = av.open(str(path), mode="w", format=container_format, options=options)
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"{path}: cannot write a video here ({err}); check the path") from err
        try:
            stream = self._container.add_stream(codec, rate=self._rate)
            if not isinstance(stream, VideoStream):  # for the type checker: a video codec's stream is one
                raise ValueError(f"{codec} is not a video codec")
            stream.width, stream.height = even
            stream.pix_fmt = "yuv420p"
            stream.codec_context.time_base = 1 / self._rate
            stream.options = {"crf": _CRF} if codec == "libx264" else {"crf": "32", "b": "0"}
            self._stream = stream
        except (av.FFmpegError, ValueError) as err:
            self._container.close()
            raise VideoError(f"{path}: FFmpeg cannot encode {codec} ({err}); reinstall PyAV (av)") from err

    def write(self, image: NDArray[np.uint8]) -> None:
        """Encode one BGR frame of the writer's size.

        Raises:
            VideoError: The frame has another size, or FFmpeg fails (a full disk, say).
        """
        if (image.shape[1], image.shape[0]) != self.size:
            raise VideoError(f"{self.path}: frame {self.frames} is {image.shape[1]}x{image.shape[0]}, "
                             f"not {self.size[0]}x{self.size[1]} as the first")
        right, bottom = self.size[0] % 2, self.size[1] % 2
        if right or bottom:
            image = np.asarray(cv2.copyMakeBorder(image, 0, bottom, 0, right, cv2.BORDER_REPLICATE), np.uint8)
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        frame.pts = self.frames
        frame.time_base = 1 / self._rate
        self._mux(frame)
        self.frames += 1

    def _mux(self, frame: av.VideoFrame | None) -> None:
        try:
            self._container.mux(self._stream.encode(frame))
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"{self.path}: cannot write the video ({err}); check the disk") from err

    def close(self) -> None:
        """Flush the encoder and finish the file (with faststart, FFmpeg moves the index to the front).

        Raises:
            VideoError: FFmpeg cannot finish the file.
        """
        try:
            self._mux(None)
        finally:
            try:
                self._container.close()
            except (av.FFmpegError, OSError) as err:
                raise VideoError(f"{self.path}: cannot finish the video ({err}); check the disk") from err

    def abandon(self) -> None:
        """Close the file without flushing (the caller deletes it)."""
        with contextlib.suppress(av.FFmpegError, OSError):
            self._container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()
        else:
            self.abandon()
