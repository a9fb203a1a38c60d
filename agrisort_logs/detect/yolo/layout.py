"""Which YOLO output layout a model has, from the metadata its exporter wrote or from its output shapes.

* YOLOv5 (``export.py``): output 0 is (batch, anchors, 5 + classes [+ 32 mask coefficients]): centre x,
  centre y, width, height in input pixels, objectness, class scores (sigmoided); a score is objectness
  times class score.
* YOLOv8/11 (ultralytics): output 0 is (batch, 4 + classes [+ 32 mask coefficients], anchors): the same
  box, then class scores, no objectness.

A segmentation model's second output (the mask prototypes, (batch, 32, rows/4, columns/4)) and the mask
coefficients are ignored. An ultralytics export says its task and class names; a YOLOv5 export says its
class names. Without them, a shape whose middle dimension is the smaller is YOLOv8/11 and the other way
round YOLOv5, and the number of mask coefficients is the prototypes' channel count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agrisort_logs.detect.errors import ModelLayoutError
from agrisort_logs.detect.yolo.metadata import ModelMetadata

__all__ = ["MASK_COEFFICIENTS", "Layout", "recognise_layout"]

MASK_COEFFICIENTS = 32
"""The mask coefficients per box of the YOLOv5 and YOLOv8/11 segmentation heads."""

Family = Literal["yolov5", "yolov8"]


@dataclass(frozen=True)
class Layout:
    """How to read a model's first output.

    Attributes:
        family: ``yolov5`` (objectness, rows are anchors) or ``yolov8`` (YOLOv8/11: no objectness).
        task: ``detect``, ``segment`` or ``pose`` (for ``pose`` the keypoints are ignored).
        classes: The number of class scores.
        extra: The columns after the class scores, ignored (mask coefficients, keypoints).
        channels_first: Whether the output is (batch, columns, anchors) rather than (batch, anchors,
            columns).
        source: Where the layout was read from: ``metadata`` or ``output shape``.
    """

    family: Family
    task: str
    classes: int
    extra: int
    channels_first: bool
    source: str

    @property
    def head(self) -> int:
        """The columns before the class scores: the box (4) and, for YOLOv5, objectness."""
        return 5 if self.family == "yolov5" else 4

    @property
    def columns(self) -> int:
        """The values per anchor."""
        return self.head + self.classes + self.extra

    def __str__(self) -> str:
        plural = "class" if self.classes == 1 else "classes"
        return f"{self.family}-{self.task}, {self.classes} {plural}, from {self.source}"


def recognise_layout(output: tuple[int, ...], second: tuple[int, ...] | None, meta: ModelMetadata) -> Layout:
    """The layout of a model whose first output has shape ``output`` (second output: ``second``).

    Args:
        output: The first output's shape, (batch, a, b).
        second: The second output's shape, where there is one.
        meta: What the model file says of itself.

    Raises:
        ModelLayoutError: The output is not a YOLO detection output, or disagrees with the metadata.
    """
    if meta.end2end:
        raise ModelLayoutError(
            "the model was exported with NMS built in (end2end or nms=True); export it again without "
            "(ultralytics: nms=False; a YOLO26/YOLOv10 model: end2end=False)"
        )
    if meta.task in ("classify", "obb"):
        raise ModelLayoutError(f"an ultralytics {meta.task} model gives no upright boxes (detect or segment)")
    if len(output) != 3 or min(output[1:]) < 5:
        raise ModelLayoutError(
            f"the first output has shape {tuple(output)}; a YOLO detector gives "
            "(batch, anchors, 5 + classes) (YOLOv5) or (batch, 4 + classes, anchors) (YOLOv8/11)"
        )
    a, b = output[1], output[2]
    channels_first = a < b
    family: Family = "yolov8" if meta.task is not None or channels_first else "yolov5"
    columns = min(a, b) if family == "yolov8" else b
    head = 5 if family == "yolov5" else 4
    protos = second[1] if second is not None and len(second) == 4 else None
    if meta.names is not None:
        classes = len(meta.names)
        extra = columns - head - classes
        if extra < 0:
            raise ModelLayoutError(
                f"the metadata names {classes} classes but the first output {tuple(output)} has "
                f"{columns} values per anchor ({family}: {head} + classes + extras)"
            )
        source = "metadata"
    else:
        if meta.task == "pose":
            raise ModelLayoutError("an ultralytics pose model without class names in its metadata")
        extra = MASK_COEFFICIENTS if meta.task == "segment" else (protos or 0)
        classes = columns - head - extra
        if classes < 1:
            raise ModelLayoutError(
                f"the first output {tuple(output)} has {columns} values per anchor: too few for {family} "
                f"({head} + classes{' + ' + str(extra) + ' mask coefficients' if extra else ''})"
            )
        source = "output shape"
    task = meta.task or ("segment" if extra and protos == extra else "detect")
    return Layout(family, task, classes, extra, channels_first if family == "yolov8" else False, source)
