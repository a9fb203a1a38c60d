"""The messages of a converted recording: each frame's image (compressed or raw) and its detections."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import FrameError
from agrisort_logs.recording.imagedecode import decode_encoded
from agrisort_logs.rosmsgs import encode_detections
from converters.errors import ConversionError

__all__ = [
    "COMPRESSED_IMAGE_TYPE",
    "IMAGE_KINDS",
    "JPEG_QUALITY",
    "RAW_IMAGE_TYPE",
    "ROW_PADDING",
    "FrameMessages",
    "SourceFrame",
]

IMAGE_KINDS = ("jpeg", "png", "rgb8", "bgr8", "mono8", "rgb8-padded")
"""Image encodings: compressed (jpeg, png) or raw (rgb8, bgr8, mono8; rgb8-padded has a padded step)."""

COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
RAW_IMAGE_TYPE = "sensor_msgs/msg/Image"
ROW_PADDING = 64
"""Bytes of padding at the end of each row for the ``rgb8-padded`` kind."""

JPEG_QUALITY = 95
"""Quality of JPEGs this module encodes (frames given as arrays, or non-JPEG files)."""

_RAW_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgb8-padded": 3}


@dataclass
class SourceFrame:
    """One frame to write: an image file, or a BGR array, with its detections.

    Attributes:
        index: 0-based frame index (it sets the stamp).
        path: The image file, or None when ``array`` holds the pixels.
        array: BGR pixels, or None when ``path`` is read.
        boxes: (N, 4) [x1, y1, x2, y2] in pixels.
        scores: (N,) scores.
        offset_ns: Its stamp after the recording's start (a video's own timestamp), or None for
            ``index / fps``.
    """

    index: int
    path: Path | None
    array: NDArray[np.uint8] | None
    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]
    offset_ns: int | None = None

    def bgr(self) -> NDArray[np.uint8]:
        """The image as BGR pixels (the file decoded when the frame is a file).

        Raises:
            ConversionError: The file cannot be read or decoded.
        """
        if self.array is not None:
            return self.array
        if self.path is None:
            raise ConversionError(f"frame {self.index}: has neither pixels nor an image file")
        try:
            return decode_encoded(self.path.read_bytes(), cv2.IMREAD_COLOR)
        except (OSError, FrameError) as err:  # a corrupt JPEG is an error here, not a grey patch
            raise ConversionError(f"{self.path}: cannot read or decode the image ({err})") from err

    def encoded(self, ext: str) -> bytes:
        """The image as a compressed file: the file's own bytes when it already is one of this type."""
        if self.path is not None and self.path.suffix.lower() in _SUFFIXES[ext]:
            try:
                return self.path.read_bytes()
            except OSError as err:
                raise ConversionError(f"{self.path}: cannot read the image ({err})") from err
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if ext == ".jpg" else []
        ok, buf = cv2.imencode(ext, self.bgr(), params)
        if not ok:
            raise ConversionError(f"{self.path or f'frame {self.index}'}: cannot encode the image as {ext}")
        return bytes(buf)


_SUFFIXES = {".jpg": (".jpg", ".jpeg"), ".png": (".png",)}


class FrameMessages:
    """Builds the serialised messages of one recording.

    Args:
        store: The type store the messages are serialised with.
        ros_version: 1 (ROS 1 serialisation) or 2 (CDR).
        image: The image kind, one of :data:`IMAGE_KINDS`.
        frame_id: ``header.frame_id`` of every message.
    """

    def __init__(self, store: Typestore, ros_version: int, image: str, frame_id: str) -> None:
        self.store = store
        self.ros_version = ros_version
        self.image = image
        self.frame_id = frame_id
        types = store.types
        self._header = types["std_msgs/msg/Header"]
        self._time = types["builtin_interfaces/msg/Time"]
        self._compressed = types[COMPRESSED_IMAGE_TYPE]
        self._raw = types[RAW_IMAGE_TYPE]
        self._serialize: Callable[[object, str], memoryview] = (
            store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
        )
        self.width = 0
        self.height = 0

    @property
    def image_type(self) -> str:
        """The image topic's message type."""
        return COMPRESSED_IMAGE_TYPE if self.image in ("jpeg", "png") else RAW_IMAGE_TYPE

    def _header_of(self, stamp_ns: int, seq: int) -> Any:
        stamp = self._time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        if self.ros_version == 1:
            return self._header(seq=seq, stamp=stamp, frame_id=self.frame_id)
        return self._header(stamp=stamp, frame_id=self.frame_id)

    def _note_size(self, frame: SourceFrame, w: int, h: int) -> None:
        if self.width and (w, h) != (self.width, self.height):
            raise ConversionError(
                f"{frame.path or f'frame {frame.index}'}: image is {w}x{h}, "
                f"the recording's first frame was {self.width}x{self.height}"
            )
        self.width, self.height = w, h

    def image_message(self, frame: SourceFrame, stamp_ns: int) -> bytes:
        """The serialised image message of a frame, stamped ``stamp_ns``.

        Raises:
            ConversionError: The image cannot be read or encoded, or its size differs from the first frame's.
        """
        header = self._header_of(stamp_ns, frame.index)
        if self.image in ("jpeg", "png"):
            if frame.array is not None:
                self._note_size(frame, frame.array.shape[1], frame.array.shape[0])
            payload = frame.encoded(".jpg" if self.image == "jpeg" else ".png")
            msg = self._compressed(
                header=header, format=self.image, data=np.frombuffer(payload, dtype=np.uint8)
            )
            return bytes(self._serialize(msg, COMPRESSED_IMAGE_TYPE))
        bgr = frame.bgr()
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ConversionError(
                f"{frame.path or f'frame {frame.index}'}: expected a BGR uint8 (H, W, 3) image, "
                f"got {bgr.dtype} {bgr.shape}"
            )
        h, w = bgr.shape[:2]
        self._note_size(frame, w, h)
        if self.image == "mono8":
            pixels: NDArray[np.uint8] = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        elif self.image == "bgr8":
            pixels = bgr
        else:
            pixels = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        step = w * _RAW_CHANNELS[self.image]
        if self.image == "rgb8-padded":
            rows = np.zeros((h, step + ROW_PADDING), dtype=np.uint8)
            rows[:, :step] = pixels.reshape(h, step)
            pixels, step = rows, step + ROW_PADDING
        msg = self._raw(
            header=header,
            height=h,
            width=w,
            encoding="rgb8" if self.image == "rgb8-padded" else self.image,
            is_bigendian=0,
            step=step,
            data=np.ascontiguousarray(pixels).reshape(-1),
        )
        return bytes(self._serialize(msg, RAW_IMAGE_TYPE))

    def detections_message(self, frame: SourceFrame, stamp_ns: int) -> bytes:
        """The serialised Detection2DArray of a frame's boxes, stamped ``stamp_ns``."""
        return encode_detections(
            self.store,
            self.ros_version,
            stamp_ns,
            self.frame_id,
            frame.boxes,
            frame.scores,
        )
