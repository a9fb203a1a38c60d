"""AgriSORT, the tracking algorithm: filter, camera motion, association, track life cycle.

The package knows no file format: it takes boxes, scores and optionally the image of each
frame, and returns the tracks.
"""

from tracker.agrisort import AgriSORT
from tracker.association import Assignment, assign, iou_matrix
from tracker.base import BackfilledBox, MotionSource, Tracker, Tracks
from tracker.boxes import cxcywh_to_xyxy, xywh_to_xyxy, xyxy_to_cxcywh, xyxy_to_xywh
from tracker.cmc import (
    CMC_METHODS,
    CameraMotion,
    IdentityEstimator,
    LKEstimator,
    MotionEstimator,
    ORBEstimator,
    RetryEstimator,
    make_estimator,
)
from tracker.config import PRESETS, TrackerConfig
from tracker.errors import ConfigError, InputError, TrackerError
from tracker.kalman import BoxKalmanFilter
from tracker.keyframes import KeyframeData, KeyframeStore, MemoryKeyframes
from tracker.loops import Closure, LoopCloser, LoopStats
from tracker.posegraph import Alignment, align_poses
from tracker.rowframe import RowFrame
from tracker.stitch import Merge, StitchResult, stitch

__all__ = [
    "CMC_METHODS",
    "PRESETS",
    "AgriSORT",
    "Alignment",
    "Assignment",
    "BackfilledBox",
    "BoxKalmanFilter",
    "CameraMotion",
    "Closure",
    "ConfigError",
    "IdentityEstimator",
    "InputError",
    "KeyframeData",
    "KeyframeStore",
    "LKEstimator",
    "LoopCloser",
    "LoopStats",
    "MemoryKeyframes",
    "Merge",
    "MotionEstimator",
    "MotionSource",
    "ORBEstimator",
    "RetryEstimator",
    "RowFrame",
    "StitchResult",
    "Tracker",
    "TrackerConfig",
    "TrackerError",
    "Tracks",
    "align_poses",
    "assign",
    "cxcywh_to_xyxy",
    "iou_matrix",
    "make_estimator",
    "stitch",
    "xywh_to_xyxy",
    "xyxy_to_cxcywh",
    "xyxy_to_xywh",
]
