"""A YOLO detector: YOLOv5 and YOLOv8/11 models exported to TorchScript or ONNX, run on full-size frames.

:func:`load_detector` opens a model file (TorchScript on torch, ONNX on onnxruntime; a pickled training
checkpoint only when trusted), reads its layout, class names and input size from the exporter's
metadata or from its shapes, and gives a :class:`YoloDetector` whose ``detect`` takes a batch of BGR
frames and gives each its :class:`~agrisort_logs.detect.base.Detections` in the frame's own pixels:
letterboxed as the exporters train, decoded, NMS'd (class-aware by default, OpenCV's NMS, no torchvision)
and mapped back. torch and onnxruntime are the ``detect`` extra, imported only when a model is opened.
"""

from agrisort_logs.detect.yolo.backends import Backend, ModelFormat, sniff_format
from agrisort_logs.detect.yolo.decode import MAX_DETECTIONS, MAX_NMS, Decoder
from agrisort_logs.detect.yolo.detector import DEFAULT_IMGSZ, YoloDetector, load_detector
from agrisort_logs.detect.yolo.layout import Layout, recognise_layout
from agrisort_logs.detect.yolo.letterbox import PAD_VALUE, Letterbox, as_bgr, letterbox, make_batch
from agrisort_logs.detect.yolo.metadata import ModelMetadata

__all__ = [
    "DEFAULT_IMGSZ",
    "MAX_DETECTIONS",
    "MAX_NMS",
    "PAD_VALUE",
    "Backend",
    "Decoder",
    "Layout",
    "Letterbox",
    "ModelFormat",
    "ModelMetadata",
    "YoloDetector",
    "as_bgr",
    "letterbox",
    "load_detector",
    "make_batch",
    "recognise_layout",
    "sniff_format",
]
