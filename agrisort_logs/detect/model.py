"""A camera whose detections come from a model run by the tool (``process --model``), not from the recording.

:class:`ModelOptions` says which model and how; :class:`ModelDetections` hands every frame on at once (the
detections are filled in after decoding, by :class:`agrisort_logs.pipeline.detecting.ModelStage`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from agrisort_logs.detect.base import DetectionSource, Frame

__all__ = ["DEFAULT_BATCH_CPU", "DEFAULT_BATCH_GPU", "ModelDetections", "ModelOptions"]

DEFAULT_BATCH_CPU = 4
"""Frames per model call on the CPU."""
DEFAULT_BATCH_GPU = 16
"""Frames per model call on a GPU."""


@dataclass
class ModelOptions:
    """The detector ``process`` runs on every frame of every camera.

    Attributes:
        path: A YOLOv5 / YOLOv8 / YOLO11 TorchScript or ONNX export (or, with ``trust_model``, a checkpoint).
        device: ``cpu``, ``cuda`` or ``cuda:N``.
        imgsz: The model's input size where the export does not fix one (default: its own, else 640).
        conf: Smallest score kept (the exporters' default, 0.25).
        iou: NMS IoU (the exporters' default, 0.45).
        classes: Class indexes or names to keep (empty: all).
        batch: Frames per model call (None: 4 on the CPU, 16 on a GPU).
        trust_model: Allow loading a pickled training checkpoint (it runs code from the file).
        save_detections: Write the model's detections as ``<image topic>/agrisort/detections``.
    """

    path: Path
    device: str = "cpu"
    imgsz: int | None = None
    conf: float = 0.25
    iou: float = 0.45
    classes: list[str] = field(default_factory=list)
    batch: int | None = None
    trust_model: bool = False
    save_detections: bool = False

    @property
    def batch_size(self) -> int:
        """The batch used."""
        if self.batch is not None:
            return self.batch
        return DEFAULT_BATCH_GPU if self.device.startswith("cuda") else DEFAULT_BATCH_CPU


class ModelDetections(DetectionSource):
    """Every frame is ready at once; its detections come from the model after decoding.

    Args:
        description: What the summary says (the model and how it runs).
    """

    kind = "model"

    def __init__(self, description: str) -> None:
        super().__init__()
        self._description = description

    @property
    def description(self) -> str:
        """What the summary says of the source."""
        return self._description

    def ready(self, final: bool) -> list[Frame]:
        """Every frame pushed so far."""
        out = []
        while self.pending:
            out.append(self._pop())
        return out
