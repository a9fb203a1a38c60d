"""A YOLO detector on full-resolution frames: :func:`load_detector` opens a model, ``detect`` runs it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.detect.base import Detections
from agrisort_logs.detect.errors import DetectorOptionError, DetectorRunError, ModelFileError
from agrisort_logs.detect.yolo.backends import Backend, open_model
from agrisort_logs.detect.yolo.decode import Decoder
from agrisort_logs.detect.yolo.layout import Layout, recognise_layout
from agrisort_logs.detect.yolo.letterbox import make_batch

__all__ = ["DEFAULT_IMGSZ", "YoloDetector", "load_detector"]

DEFAULT_IMGSZ = 640
"""The input size of a model whose file fixes none and for which none is given."""

DEFAULT_STRIDE = 32


class YoloDetector:
    """An opened YOLO model with its thresholds: frames in, :class:`Detections` in frame pixels out.

    Made by :func:`load_detector`. It holds no frames between calls.

    Attributes:
        path: The model file.
        backend: The opened model (format, runtime, device, metadata).
        layout: How its first output is read (``str(layout)``: ``yolov8-segment, 1 class, from
            metadata``).
        names: The class names, by class index (``"0"``, ``"1"``... where the file names none).
        imgsz: The model's input size (rows, columns).
        imgsz_fixed: Whether the model file fixes it (else it was given, or defaulted, stride-aligned).
        fixed_batch: The batch size the model takes, where it takes only one (an ONNX export with a
            fixed first dimension, a TorchScript one that fails on a batch of 2): frames then run that many
            at a time, the last batch padded. None: any batch, one call per ``detect``.
        batch_checked: Whether the batch was found by running the model on a batch of 2 at load (a
            TorchScript export, whose metadata's batch is only the example it was traced with).
        decoder: Thresholds, class filter and NMS.
    """

    def __init__(
        self,
        path: Path,
        backend: Backend,
        layout: Layout,
        imgsz: tuple[int, int],
        fixed_batch: int | None,
        decoder: Decoder,
        imgsz_fixed: bool = False,
    ) -> None:
        self.path = path
        self.backend = backend
        self.layout = layout
        self.names = list(decoder.names)
        self.imgsz = imgsz
        self.imgsz_fixed = imgsz_fixed
        self.fixed_batch = fixed_batch
        self.batch_checked = False
        self.decoder = decoder

    def detect(self, frames: Sequence[NDArray[np.uint8]]) -> list[Detections]:
        """The detections of each frame, in order, with boxes in the frame's own pixels.

        Args:
            frames: BGR uint8 images (grey and BGRA are converted), of any sizes.

        Raises:
            DetectorInputError: A frame is not an 8-bit grey, BGR or BGRA image.
            DetectorRunError: The model fails on a batch.
        """
        frames = list(frames)
        step = self.fixed_batch or max(len(frames), 1)
        out: list[Detections] = []
        for start in range(0, len(frames), step):
            chunk = frames[start : start + step]
            batch, boxes = make_batch(chunk, self.imgsz, self.fixed_batch)
            try:
                output = self.backend.run(batch)[0]
            except DetectorRunError as err:
                raise DetectorRunError(f"{self.path.name}: the model failed on a batch: {err}") from err
            if output.ndim != 3 or output.shape[0] < len(chunk):
                raise DetectorRunError(
                    f"{self.path.name}: the model gave an output of shape {output.shape} "
                    f"for {len(chunk)} frames"
                )
            out.extend(self.decoder(output[i], box) for i, box in enumerate(boxes))
        return out

    @property
    def batch_description(self) -> str:
        """How frames go to the model: in one call per ``detect``, or so many at a time."""
        if self.fixed_batch is None:
            checked = ", checked at load" if self.batch_checked else ""
            return f"dynamic batch (one call per batch of frames{checked})"
        if self.fixed_batch == 1:
            return "fixed batch 1 (frames run one at a time)"
        return f"fixed batch {self.fixed_batch} (frames run {self.fixed_batch} at a time)"

    def describe(self) -> str:
        """One line for the summary: the file, its runtime and device, layout, input, batch and thresholds."""
        b, d = self.backend, self.decoder
        runtime = {"torchscript": "TorchScript", "onnx": "ONNX", "checkpoint": "checkpoint"}[b.format]
        wanted = (
            "" if d.classes is None else f", classes {', '.join(self.names[i] for i in sorted(d.classes))}"
        )
        how = "fixed by the model" if self.imgsz_fixed else "chosen"
        text = (
            f"{self.path.name}: {runtime} on {b.runtime} ({b.device}); {self.layout}; "
            f"input {self.imgsz[0]}x{self.imgsz[1]} ({how}); "
            f"{self.batch_description}; conf {d.conf:g}, "
            f"NMS IoU {d.iou:g} {'class-agnostic' if d.class_agnostic else 'class-aware'}{wanted}"
        )
        return "; ".join([text, *b.notes])

    def summary(self) -> dict[str, Any]:
        """The detector's settings as JSON-ready values, for ``summary.json``."""
        d = self.decoder
        return {
            "model": str(self.path),
            "format": self.backend.format,
            "runtime": self.backend.runtime,
            "device": self.backend.device,
            "layout": str(self.layout),
            "names": self.names,
            "imgsz": list(self.imgsz),
            "imgsz_fixed": self.imgsz_fixed,
            "batch": self.fixed_batch if self.fixed_batch is not None else "dynamic",
            "batch_checked": self.batch_checked,
            "conf": d.conf,
            "iou": d.iou,
            "nms": "class-agnostic" if d.class_agnostic else "class-aware",
            "classes": None if d.classes is None else [self.names[i] for i in sorted(d.classes)],
            "notes": list(self.backend.notes),
        }


def load_detector(
    path: str | Path,
    *,
    device: str = "cpu",
    imgsz: int | Sequence[int] | None = None,
    conf: float = 0.25,
    iou: float = 0.45,
    classes: Sequence[int | str] | None = None,
    class_agnostic: bool = False,
    trust_model: bool = False,
) -> YoloDetector:
    """Open a YOLOv5 or YOLOv8/11 model (TorchScript, ONNX, or a trusted checkpoint) to detect with.

    The input size, class names and output layout come from the exporter's metadata where the file has
    it, else from the model's input and output shapes (the model runs once on a blank input here).

    Args:
        path: The model file: a TorchScript export (``.torchscript``), an ONNX export (``.onnx``), or a
            pickled training checkpoint (``.pt``, only with ``trust_model``).
        device: ``cpu``, ``cuda`` or ``cuda:N``; where CUDA is not available the model runs on the CPU
            and :meth:`YoloDetector.describe` says so.
        imgsz: The input size (one number: square; or rows, columns) for a model whose file does not fix
            one; rounded up to the model's stride. Default: the export's own, else 640.
        conf: Detections need a score above this.
        iou: NMS drops a box whose IoU with a better one is above this.
        classes: The classes to keep, by index or name; None keeps all.
        class_agnostic: NMS across classes rather than within each class.
        trust_model: Allow a pickled checkpoint (loading it runs code from the file).

    Raises:
        DetectorOptionError: An option is out of range or does not fit the model.
        DetectorDependencyError: torch (TorchScript, checkpoints) or onnxruntime (ONNX) is not installed.
        UntrustedModelError: The file is a pickled checkpoint and ``trust_model`` is false.
        ModelFileError: The file is missing, unreadable, not a model, or not a YOLO layout (its
            subclasses :class:`ModelLayoutError`, :class:`CheckpointError`).
    """
    path = Path(path)
    for name, value in (("conf", conf), ("iou", iou)):
        if not 0.0 <= value <= 1.0:
            raise DetectorOptionError(f"--{name} must be between 0 and 1, not {value:g}")
    if device != "cpu" and not (device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit())):
        raise DetectorOptionError(f"--device must be cpu, cuda or cuda:N, not {device!r}")
    asked = _size(imgsz)
    backend = open_model(path, device, trust_model)
    meta = backend.metadata
    size, imgsz_fixed = _input_size(path, backend, asked)
    fixed_batch = _fixed_batch(backend)
    probe = np.zeros((fixed_batch or 1, 3, *size), dtype=np.float32)
    try:
        outputs = backend.run(probe, first_only=False)
    except DetectorRunError as err:
        raise ModelFileError(f"{path}: the model does not run on a {probe.shape} input: {err}") from err
    if not outputs:
        raise ModelFileError(f"{path}: the model gives no output tensor")
    layout = recognise_layout(outputs[0].shape, outputs[1].shape if len(outputs) > 1 else None, meta)
    batch_checked = backend.format == "torchscript" and meta.dynamic is not True
    if batch_checked:
        fixed_batch = _probe_batch(backend, size, outputs[0], meta.batch)
    names = list(meta.names) if meta.names is not None else [str(i) for i in range(layout.classes)]
    decoder = Decoder(layout, names, float(conf), float(iou), _class_filter(classes, names), class_agnostic)
    detector = YoloDetector(path, backend, layout, size, fixed_batch, decoder, imgsz_fixed)
    detector.batch_checked = batch_checked
    return detector


def _size(imgsz: int | Sequence[int] | None) -> tuple[int, int] | None:
    if imgsz is None:
        return None
    values = (imgsz, imgsz) if isinstance(imgsz, int) else tuple(imgsz)
    if len(values) == 1:
        values = (values[0], values[0])
    if len(values) != 2 or not all(isinstance(v, int) and v > 0 for v in values):
        raise DetectorOptionError(f"--imgsz must be one or two positive whole numbers, not {imgsz!r}")
    return int(values[0]), int(values[1])


def _input_size(path: Path, backend: Backend, asked: tuple[int, int] | None) -> tuple[tuple[int, int], bool]:
    """The model's input size and whether its file fixes it (else: the one asked for, stride-aligned)."""
    meta = backend.metadata
    fixed: tuple[int, int] | None = None
    if backend.input_shape is not None and len(backend.input_shape) == 4:
        rows, cols = backend.input_shape[2], backend.input_shape[3]
        if rows is not None and cols is not None:
            fixed = (rows, cols)
    elif backend.format == "torchscript" and meta.dynamic is not True:
        fixed = meta.imgsz
    stride = meta.stride or DEFAULT_STRIDE
    if fixed is not None:
        if asked is not None and _aligned(asked, stride) != fixed:
            raise DetectorOptionError(
                f"{path.name} was exported for {fixed[0]}x{fixed[1]} input only, not --imgsz "
                f"{asked[0]}x{asked[1]}: leave --imgsz out, or export the model again at that size"
            )
        return fixed, True
    return _aligned(asked or meta.imgsz or (DEFAULT_IMGSZ, DEFAULT_IMGSZ), stride), False


def _aligned(size: tuple[int, int], stride: int) -> tuple[int, int]:
    """``size`` rounded up to multiples of ``stride``, as the exporters' ``check_imgsz`` does."""
    return (max(math.ceil(size[0] / stride), 1) * stride, max(math.ceil(size[1] / stride), 1) * stride)


def _fixed_batch(backend: Backend) -> int | None:
    """The batch the file fixes (an ONNX input's first dimension); None: dynamic, or found by a probe."""
    if backend.input_shape is not None:
        return backend.input_shape[0] if backend.input_shape else None
    return None


def _probe_batch(
    backend: Backend, size: tuple[int, int], single: NDArray[np.float32], exported: int | None
) -> int | None:
    """None where a TorchScript model runs a batch of 2 blank frames as it ran one, else its fixed batch.

    A traced export's batch (its metadata's ``batch``) is only the example it was traced with: the YOLO
    heads read the batch size from the input, so most run any batch.
    """
    try:
        out = backend.run(np.zeros((2, 3, *size), dtype=np.float32))[0]
    except DetectorRunError:
        return exported or 1
    if out.shape != (2, *single.shape[1:]) or not np.allclose(out, single[:1], rtol=1e-4, atol=1e-3):
        return exported or 1
    return None


def _class_filter(classes: Sequence[int | str] | None, names: list[str]) -> frozenset[int] | None:
    """The class indices to keep, from indices, digit strings or names."""
    if classes is None:
        return None
    wanted: set[int] = set()
    known = ", ".join(f"{i} {n!r}" for i, n in enumerate(names))
    for c in classes:
        if isinstance(c, str) and c in names:
            wanted.add(names.index(c))
        elif isinstance(c, int) or (isinstance(c, str) and c.strip().isdigit()):
            index = int(c)
            if not 0 <= index < len(names):
                raise DetectorOptionError(f"--classes: the model has no class {index} (it has {known})")
            wanted.add(index)
        else:
            raise DetectorOptionError(f"--classes: the model has no class {c!r} (it has {known})")
    return frozenset(wanted)
