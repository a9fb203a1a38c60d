"""Decoding images for tracking on worker threads, handed back in the order they were submitted.

With workers, each camera's motion is estimated ahead too: a thread of its own runs the camera's own
estimator on every decoded frame in order (OpenCV lets go of the interpreter while it works), while the
caller's thread tracks the frames before; the tracker is then given the estimate
(:meth:`tracker.AgriSORT.update` with ``estimated``) instead of estimating on its own thread.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

from agrisort_logs.detect import Frame
from agrisort_logs.errors import EncodingError, FrameError
from agrisort_logs.pipeline.camera import CameraRun
from agrisort_logs.recording.imagedecode import decode_image, flush_stderr, jpeg_size, reduction_for
from agrisort_logs.recording.images import DecodedFrame, ImageMessage
from tracker import CameraMotion, MotionEstimator

__all__ = ["DecodeQueue", "decode_for_tracking"]

_Result = tuple[DecodedFrame | None, str, float]
_Ahead = tuple[CameraMotion | None, float]  # a frame's motion estimated ahead (None: not decoded), seconds
_InFlight = tuple[CameraRun, Frame, "Future[_Result] | None", "Future[_Ahead] | None"]
Decoded = Callable[[CameraRun, Frame, DecodedFrame | None, str], None]
"""Called with each frame in order: the decoded image, or None and the reason it failed."""


def decode_for_tracking(img: ImageMessage, work_width: int, colour: bool = False) -> DecodedFrame:
    """Decode an image as grey, a JPEG at the smallest DCT scale still ``work_width`` wide (0: full size).

    ``colour``: decode in BGR at full size instead (a detector runs on it).

    Raises:
        FrameError: The data is corrupt.
        EncodingError: The encoding cannot be decoded.
    """
    reduce = 1
    if colour:
        return decode_image(img, grey=False)
    if img.compressed:
        size = jpeg_size(img.data if isinstance(img.data, bytes) else bytes(img.data[:65536]))
        if size is not None:
            reduce = reduction_for(size[0], work_width)
    return decode_image(img, grey=True, reduce=reduce)


def _estimate_after(estimator: MotionEstimator, decoding: Future[_Result]) -> _Ahead:
    """On the motion thread: the estimate of a frame once it is decoded (None where it did not decode)."""
    decoded = decoding.result()[0]
    if decoded is None:  # the frame is skipped: the estimator never sees it, as on the caller's thread
        return None, 0.0
    t0 = time.perf_counter()
    return estimator.estimate(decoded.image), time.perf_counter() - t0


def _decode_timed(img: ImageMessage, work_width: int, colour: bool = False) -> _Result:
    """Decode on a worker: (frame or None, the reason it failed, seconds spent)."""
    t0 = time.perf_counter()
    try:
        return decode_for_tracking(img, work_width, colour), "", time.perf_counter() - t0
    except (FrameError, EncodingError) as err:
        return None, str(err), time.perf_counter() - t0


class DecodeQueue:
    """Frames decoded ahead on ``workers`` threads (0: on the caller's thread), ``workers + 1`` at most.

    With workers, each camera's motion is estimated on one more thread, in order, and left in the
    camera for its tracker (:attr:`CameraRun.ahead`).

    Args:
        workers: Decoding threads.
        on_decoded: Called on the caller's thread with each frame, in submission order.
        timings: ``decode`` (seconds spent decoding), ``decode_wait`` (seconds waited) and ``motion``
            (seconds spent estimating ahead) are added here.
    """

    def __init__(self, workers: int, on_decoded: Decoded, timings: dict[str, float]) -> None:
        self._pool = ThreadPoolExecutor(max_workers=workers) if workers > 0 else None
        # one thread: each estimator sees its frames in order
        self._motion = ThreadPoolExecutor(max_workers=1) if workers > 0 else None
        self._inflight: deque[tuple[CameraRun, Frame, Future[_Result] | None, Future[_Ahead] | None]] = (
            deque()
        )
        self._depth = max(1, workers) + 1
        self._on_decoded = on_decoded
        self._timings = timings
        timings.setdefault("motion", 0.0)

    def submit(self, cam: CameraRun, frames: list[Frame]) -> None:
        """Queue frames for decoding; hands on the oldest ones while too many are in flight."""
        for f in frames:
            fut = (
                self._pool.submit(_decode_timed, f.image, cam.work_width, cam.colour)
                if self._pool is not None
                else None
            )
            ahead = None
            if fut is not None and self._motion is not None:
                ahead = self._motion.submit(_estimate_after, cam.tracker.estimator, fut)
            self._inflight.append((cam, f, fut, ahead))
            while len(self._inflight) > self._depth:
                self._finish_one()

    def drain(self) -> None:
        """Hand on every frame still in flight."""
        while self._inflight:
            self._finish_one()

    def close(self) -> None:
        """Stop the workers (frames not handed on are dropped) and pass on the decoders' stderr."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self._motion is not None:
            self._motion.shutdown(wait=True, cancel_futures=True)
        flush_stderr()

    def _finish_one(self) -> None:
        cam, frame, fut, ahead = self._inflight.popleft()
        t0 = time.perf_counter()
        decoded, why, spent = (
            fut.result() if fut is not None else _decode_timed(frame.image, cam.work_width, cam.colour)
        )
        if ahead is not None:
            motion, seconds = ahead.result()
            self._timings["motion"] += seconds
            if motion is not None:
                cam.ahead[frame.index] = motion
        self._timings["decode"] += spent
        self._timings["decode_wait"] += time.perf_counter() - t0
        self._on_decoded(cam, frame, decoded, why)
