"""Where frames get their detections: a Detection2DArray topic paired by stamp, a MOT det.txt, or a model.

Every source has the same small interface (:class:`DetectionSource`): frames go in as they are read,
come out in order once their detections are settled.
"""

from agrisort_logs.detect.base import DetectionKind, Detections, DetectionSource, Frame
from agrisort_logs.detect.model import ModelDetections, ModelOptions
from agrisort_logs.detect.motfile import FileDetections
from agrisort_logs.detect.topic import DEFAULT_TOLERANCE_NS, TopicDetections
from agrisort_logs.detect.validate import valid_detections

__all__ = [
    "DEFAULT_TOLERANCE_NS",
    "DetectionKind",
    "DetectionSource",
    "Detections",
    "FileDetections",
    "Frame",
    "ModelDetections",
    "ModelOptions",
    "TopicDetections",
    "valid_detections",
]
