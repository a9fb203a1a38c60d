"""Third-party multi-object trackers wrapped as benchmark peers.

Each peer consumes the same per-frame detections as our own tracker and reports
its tracks in one common array layout, so the benchmark can score them side by
side. Two external sources are supported, both optional (see
``benchmarks/install_peers.sh``):

* roboflow ``trackers`` (Apache-2.0): SORT, ByteTrack, OC-SORT and BoT-SORT
  with its camera motion compensation (sparse optical flow) enabled.
* ``boxmot`` (AGPL-3.0): ByteTrack, OcSort and BotSort with sparse optical flow
  CMC ("sof") and no appearance (ReID) model. boxmot is only ever run here, as
  an external peer; the product never imports it and none of its code is copied.

Every peer runs with its library's default parameters; only the frame rate is
passed where the constructor takes one. The libraries number tracks from 0; the
adapters add 1 so the ids are valid MOT ids (> 0). A library that is not
installed simply drops its peers from :func:`available_peers`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

__all__ = ["PEER_NAMES", "Peer", "available_peers", "make_peer"]


class Peer(Protocol):
    """One fresh tracker instance, fed one frame of detections at a time."""

    name: str
    needs_frames: bool

    def update(self, dets: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        """Track one frame.

        Args:
            dets: ``(N, 5)`` float array ``x1, y1, x2, y2, score`` in pixels; N may be 0.
            frame: the BGR uint8 ``(H, W, 3)`` image of the frame, or None when
                ``needs_frames`` is False.

        Returns:
            ``(M, 5)`` float array ``x1, y1, x2, y2, track_id`` of the tracks the
            peer reports for this frame.
        """
        ...


_EMPTY_TRACKS_SHAPE = (0, 5)


def _as_dets(dets: np.ndarray) -> np.ndarray:
    """Return ``dets`` as a float64 ``(N, 5)`` array, also for an empty input."""
    arr = np.asarray(dets, dtype=np.float64)
    if arr.size == 0:
        return np.empty((0, 5), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 5:
        raise ValueError(f"detections must have shape (N, 5), got {arr.shape}")
    return arr[:, :5]


def _check_frame(name: str, frame: np.ndarray | None) -> np.ndarray:
    if frame is None:
        raise ValueError(f"peer {name!r} needs the frame image (needs_frames is True)")
    return frame


# --------------------------------------------------------------------------- roboflow trackers


class _RoboflowPeer:
    """Adapter for a roboflow ``trackers`` tracker (``sv.Detections`` in, out)."""

    def __init__(self, name: str, tracker: Any, needs_frames: bool) -> None:
        import supervision as sv

        self.name = name
        self.needs_frames = needs_frames
        self._sv = sv
        self._tracker = tracker

    def update(self, dets: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        d = _as_dets(dets)
        detections = self._sv.Detections(
            xyxy=d[:, :4].astype(np.float32),
            confidence=d[:, 4].astype(np.float32),
            class_id=np.zeros(len(d), dtype=int),
        )
        if self.needs_frames:
            out = self._tracker.update(detections, frame=_check_frame(self.name, frame))
        else:
            # SORT, ByteTrack and OC-SORT ignore the frame and warn when given one.
            out = self._tracker.update(detections)
        ids = out.tracker_id
        if len(out) == 0 or ids is None:
            return np.empty(_EMPTY_TRACKS_SHAPE, dtype=np.float64)
        ids = np.asarray(ids)
        keep = ids >= 0  # -1: a detection with no confirmed track
        result = np.empty((int(keep.sum()), 5), dtype=np.float64)
        result[:, :4] = np.asarray(out.xyxy)[keep]
        result[:, 4] = ids[keep] + 1
        return result


def _roboflow_sort(fps: float) -> Peer:
    from trackers import SORTTracker

    return _RoboflowPeer("roboflow SORT", SORTTracker(frame_rate=float(fps)), needs_frames=False)


def _roboflow_bytetrack(fps: float) -> Peer:
    from trackers import ByteTrackTracker

    return _RoboflowPeer("roboflow ByteTrack", ByteTrackTracker(frame_rate=float(fps)), needs_frames=False)


def _roboflow_ocsort(fps: float) -> Peer:
    from trackers import OCSORTTracker

    return _RoboflowPeer("roboflow OC-SORT", OCSORTTracker(frame_rate=float(fps)), needs_frames=False)


def _roboflow_botsort(fps: float) -> Peer:
    from trackers import BoTSORTTracker

    # enable_cmc=True is the library default (method "sparseOptFlow"); stated here
    # because this peer is meant to be the camera-motion-compensated one.
    tracker = BoTSORTTracker(frame_rate=float(fps), enable_cmc=True)
    return _RoboflowPeer("roboflow BoT-SORT (CMC)", tracker, needs_frames=True)


def _roboflow_importable() -> bool:
    try:
        import supervision  # noqa: F401
        import trackers  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


# --------------------------------------------------------------------------- boxmot

# boxmot's numpy interface: detections (N, 6) x1,y1,x2,y2,conf,cls; tracks
# (M, 8) x1,y1,x2,y2,id,conf,cls,det_ind.
_BOXMOT_ID_COLUMN = 4


class _BoxmotPeer:
    """Adapter for a boxmot box tracker driven through its numpy interface."""

    def __init__(self, name: str, tracker: Any, needs_frames: bool) -> None:
        self.name = name
        self.needs_frames = needs_frames
        self._tracker = tracker

    def update(self, dets: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
        d = _as_dets(dets)
        # boxmot rejects (raises on) boxes with x2 <= x1 or y2 <= y1 and scores
        # outside [0, 1]; such rows cannot be tracked anyway, so drop / clip them.
        d = d[(d[:, 2] > d[:, 0]) & (d[:, 3] > d[:, 1])]
        rows = np.zeros((len(d), 6), dtype=np.float32)  # class column stays 0
        rows[:, :4] = d[:, :4]
        rows[:, 4] = np.clip(d[:, 4], 0.0, 1.0)
        image = _check_frame(self.name, frame) if self.needs_frames else None
        out = np.asarray(self._tracker.update(rows, image))
        if out.size == 0:
            return np.empty(_EMPTY_TRACKS_SHAPE, dtype=np.float64)
        result = np.empty((len(out), 5), dtype=np.float64)
        result[:, :4] = out[:, :4]
        result[:, 4] = out[:, _BOXMOT_ID_COLUMN] + 1
        return result


def _quiet_boxmot() -> None:
    # boxmot logs every tracker construction at INFO to stderr.
    logging.getLogger("boxmot").setLevel(logging.WARNING)


def _boxmot_frame_rate(fps: float) -> int:
    return max(1, round(fps))  # boxmot types frame_rate as int


def _boxmot_bytetrack(fps: float) -> Peer:
    from boxmot.trackers.box.bytetrack.tracker import ByteTrack

    _quiet_boxmot()
    return _BoxmotPeer("boxmot ByteTrack", ByteTrack(frame_rate=_boxmot_frame_rate(fps)), needs_frames=False)


def _boxmot_ocsort(fps: float) -> Peer:
    from boxmot.trackers.box.ocsort.tracker import OcSort

    _quiet_boxmot()
    # OcSort takes no frame rate (its track lifetime is max_age frames).
    del fps
    return _BoxmotPeer("boxmot OcSort", OcSort(), needs_frames=False)


def _boxmot_botsort(fps: float) -> Peer:
    from boxmot.trackers.box.botsort.tracker import BotSort

    _quiet_boxmot()
    # use_embeddings=False: no ReID model is built or loaded (no reid_weights given).
    tracker = BotSort(
        frame_rate=_boxmot_frame_rate(fps),
        use_cmc=True,
        cmc_method="sof",
        use_embeddings=False,
    )
    return _BoxmotPeer("boxmot BotSort (sof)", tracker, needs_frames=True)


def _boxmot_importable() -> bool:
    # Import the tracker modules themselves (not boxmot's detector / ReID parts,
    # which would need torchvision and more).
    try:
        import boxmot.trackers.box.botsort.tracker
        import boxmot.trackers.box.bytetrack.tracker
        import boxmot.trackers.box.ocsort.tracker  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


# --------------------------------------------------------------------------- registry

_FACTORIES: dict[str, tuple[Callable[[float], Peer], Callable[[], bool]]] = {
    "roboflow SORT": (_roboflow_sort, _roboflow_importable),
    "roboflow ByteTrack": (_roboflow_bytetrack, _roboflow_importable),
    "roboflow OC-SORT": (_roboflow_ocsort, _roboflow_importable),
    "roboflow BoT-SORT (CMC)": (_roboflow_botsort, _roboflow_importable),
    "boxmot ByteTrack": (_boxmot_bytetrack, _boxmot_importable),
    "boxmot OcSort": (_boxmot_ocsort, _boxmot_importable),
    "boxmot BotSort (sof)": (_boxmot_botsort, _boxmot_importable),
}

PEER_NAMES: tuple[str, ...] = tuple(_FACTORIES)


def available_peers() -> list[str]:
    """Names of the peers whose libraries import in this environment."""
    checked: dict[Callable[[], bool], bool] = {}
    names = []
    for name, (_, importable) in _FACTORIES.items():
        if importable not in checked:
            checked[importable] = importable()
        if checked[importable]:
            names.append(name)
    return names


def make_peer(name: str, fps: float) -> Peer:
    """Return a fresh tracker instance (one per sequence) for the named peer.

    Raises:
        KeyError: ``name`` is not one of :data:`PEER_NAMES`.
        ImportError: the peer's library is not installed.
    """
    try:
        factory, _ = _FACTORIES[name]
    except KeyError:
        raise KeyError(f"unknown peer {name!r}; known peers: {', '.join(PEER_NAMES)}") from None
    return factory(fps)
