"""The metadata that the YOLO exporters embed in a model file, read into one shape.

* ultralytics (YOLOv8/11) writes ``description, author, version, task, stride, batch, imgsz, names,
  args, end2end, ...``: as ONNX ``metadata_props`` (each value a Python literal as a string:
  ``"{0: 'object'}"``, ``"[640, 640]"``) and as the TorchScript extra file ``config.txt`` (one JSON
  object, ``names`` keyed by strings);
* YOLOv5's ``export.py`` writes ``stride`` and ``names`` to ONNX, and ``shape``, ``stride`` and
  ``names`` to TorchScript's ``config.txt``.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ModelMetadata", "from_config_txt", "from_onnx_props"]


@dataclass(frozen=True)
class ModelMetadata:
    """What a model file says of itself (every field None where it says nothing).

    Attributes:
        names: The class names, by class index.
        task: The ultralytics task (``detect``, ``segment``, ``pose``, ``obb``, ``classify``); None for a
            YOLOv5 export, which does not write one.
        stride: The largest stride of the network.
        imgsz: The input size the export was made for (rows, columns).
        batch: The batch size the export was made for.
        dynamic: Whether it was exported with dynamic input shapes.
        end2end: Whether the export has NMS (or a one-to-one head) built in.
        exporter: Who made it: ``ultralytics <version>``, ``yolov5``, or None.
    """

    names: tuple[str, ...] | None = None
    task: str | None = None
    stride: int | None = None
    imgsz: tuple[int, int] | None = None
    batch: int | None = None
    dynamic: bool | None = None
    end2end: bool | None = None
    exporter: str | None = None

    @property
    def empty(self) -> bool:
        """Whether the file said nothing useful."""
        return self.names is None and self.task is None and self.imgsz is None


def from_onnx_props(props: Mapping[str, str]) -> ModelMetadata:
    """The metadata of an ONNX model's ``metadata_props`` (values are Python literals as strings)."""
    values: dict[str, Any] = {}
    for key, text in props.items():
        try:
            values[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            values[key] = text
    return _parse(values)


def from_config_txt(text: str | bytes) -> ModelMetadata:
    """The metadata of a TorchScript export's ``config.txt`` (JSON; anything else: no metadata)."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    try:
        values = json.loads(text) if text.strip() else {}
    except json.JSONDecodeError:
        return ModelMetadata()
    return _parse(values) if isinstance(values, dict) else ModelMetadata()


def _parse(values: Mapping[str, Any]) -> ModelMetadata:
    args = values.get("args")
    if not isinstance(args, dict):
        args = {}
    shape = _ints(values.get("shape"))  # YOLOv5 TorchScript: [batch, 3, rows, columns]
    imgsz = _ints(values.get("imgsz"))
    if imgsz is not None and len(imgsz) == 1:
        imgsz = (imgsz[0], imgsz[0])
    batch = _int(values.get("batch"))
    if shape is not None and len(shape) == 4:
        imgsz = imgsz or shape[2:]
        batch = batch if batch is not None else shape[0]
    task = values.get("task")
    version = values.get("version")
    if task is not None or str(values.get("author", "")).lower() == "ultralytics":
        exporter: str | None = f"ultralytics {version}" if version else "ultralytics"
    elif "names" in values or "shape" in values:
        exporter = "yolov5"
    else:
        exporter = None
    dynamic = _bool(args.get("dynamic", values.get("dynamic")))
    end2end = _bool(values.get("end2end"))
    if end2end is None and _bool(args.get("nms")):
        end2end = True
    return ModelMetadata(
        names=_names(values.get("names")),
        task=str(task) if task is not None else None,
        stride=_int(values.get("stride")),
        imgsz=(imgsz[0], imgsz[1]) if imgsz is not None and len(imgsz) == 2 else None,
        batch=batch,
        dynamic=dynamic,
        end2end=end2end,
        exporter=exporter,
    )


def _names(value: Any) -> tuple[str, ...] | None:
    """Class names from a ``{index: name}`` dict (keys int or str) or a list; None if neither."""
    if isinstance(value, (list, tuple)):
        return tuple(str(v) for v in value) or None
    if not isinstance(value, dict) or not value:
        return None
    try:
        by_index = {int(k): str(v) for k, v in value.items()}
    except (TypeError, ValueError):
        return None
    if sorted(by_index) != list(range(len(by_index))):
        return None
    return tuple(by_index[i] for i in range(len(by_index)))


def _int(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return int(value)
    if isinstance(value, str) and value.strip().isdigit():
        return int(value)
    return None


def _ints(value: Any) -> tuple[int, ...] | None:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (int(value),)
    if isinstance(value, (list, tuple)) and value and all(_int(v) is not None for v in value):
        return tuple(int(v) for v in value)
    return None


def _bool(value: Any) -> bool | None:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    return None
