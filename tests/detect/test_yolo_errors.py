"""The YOLO detector's errors: each a narrow class with one line that says what to do."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from agrisort_logs.detect.errors import (
    DetectorDependencyError,
    DetectorError,
    DetectorInputError,
    ModelFileError,
    ModelLayoutError,
    UntrustedModelError,
)
from agrisort_logs.detect.yolo import Layout, as_bgr, load_detector, recognise_layout, sniff_format
from agrisort_logs.detect.yolo.metadata import ModelMetadata, from_config_txt, from_onnx_props
from agrisort_logs.errors import AgrisortLogsError, UsageError


@pytest.mark.slow
def test_the_package_imports_neither_runtime() -> None:
    code = (
        "import sys, agrisort_logs.detect.yolo; print('torch' in sys.modules, 'onnxruntime' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no such model file"):
        load_detector(tmp_path / "nope.onnx")
    with pytest.raises(ModelFileError, match="is a folder"):
        load_detector(tmp_path)
    assert issubclass(ModelFileError, DetectorError) and issubclass(DetectorError, AgrisortLogsError)


def test_files_that_are_not_models(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    garbage = tmp_path / "model.onnx"
    garbage.write_bytes(b"this is not a protobuf \xff\xfe" * 10)
    with pytest.raises(ModelFileError, match="cannot load the ONNX file") as info:
        load_detector(garbage)
    assert "\n" not in str(info.value) and info.value.__cause__ is not None
    other = tmp_path / "model.bin"
    other.write_bytes(b"GIF89a...")
    with pytest.raises(
        ModelFileError, match=r"not a TorchScript \(.torchscript\), ONNX \(.onnx\) or PyTorch"
    ):
        load_detector(other)
    archive = tmp_path / "model.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ModelFileError, match="neither a TorchScript export nor a PyTorch checkpoint"):
        load_detector(archive)


def test_a_broken_torchscript_file(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    broken = tmp_path / "model.torchscript"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("model/code/__torch__.py", "garbage")
        z.writestr("model/constants.pkl", b"garbage")
    assert sniff_format(broken) == "torchscript"
    with pytest.raises(ModelFileError, match="cannot load the TorchScript file"):
        load_detector(broken)


def test_pickled_checkpoints_are_refused(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    path = tmp_path / "best.pt"
    torch.save({"epoch": 3, "model": {"w": torch.zeros(2)}}, path)
    assert sniff_format(path) == "checkpoint"
    with pytest.raises(UntrustedModelError, match=r"pickled PyTorch checkpoint.*--trust-model") as info:
        load_detector(path)
    assert isinstance(info.value, UsageError) and "\n" not in str(info.value)
    legacy = tmp_path / "legacy.pt"
    torch.save({"model": None}, legacy, _use_new_zipfile_serialization=False)
    assert sniff_format(legacy) == "checkpoint"


@pytest.mark.parametrize(("module", "suffix"), [("onnxruntime", ".onnx"), ("torch", ".torchscript")])
def test_missing_runtime(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, module: str, suffix: str) -> None:
    path = tmp_path / f"model{suffix}"
    if suffix == ".onnx":
        path.write_bytes(b"\x08\x08")
    else:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("model/code/__torch__.py", "")
    monkeypatch.setitem(sys.modules, module, None)  # import fails as where it is not installed
    with pytest.raises(
        DetectorDependencyError, match=rf"needs {module}.*pip install 'agrisort-logs\[detect\]'"
    ):
        load_detector(path)


def test_frames_that_are_not_images() -> None:
    with pytest.raises(DetectorInputError, match="8-bit"):
        as_bgr(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(DetectorInputError, match="grey, BGR or BGRA"):
        as_bgr(np.zeros((4, 4, 2), np.uint8))
    assert as_bgr(np.zeros((4, 4, 4), np.uint8)).shape == (4, 4, 3)


def test_layouts_that_are_not_yolo() -> None:
    meta = ModelMetadata()
    with pytest.raises(ModelLayoutError, match="first output has shape"):
        recognise_layout((1, 1000), None, meta)
    with pytest.raises(ModelLayoutError, match="too few"):
        recognise_layout((1, 8400, 5), None, meta)  # YOLOv5 needs 6 columns at least
    with pytest.raises(ModelLayoutError, match="metadata names 80 classes"):
        recognise_layout((1, 6, 8400), None, ModelMetadata(names=tuple("ab" * 40)))
    with pytest.raises(ModelLayoutError, match="NMS built in"):
        recognise_layout((1, 300, 6), None, ModelMetadata(end2end=True))
    with pytest.raises(ModelLayoutError, match="obb"):
        recognise_layout((1, 20, 8400), None, ModelMetadata(task="obb"))


def test_layout_recognition() -> None:
    v8seg = recognise_layout((1, 37, 8400), (1, 32, 160, 160), ModelMetadata())
    assert v8seg == Layout("yolov8", "segment", 1, 32, True, "output shape")
    v8 = recognise_layout((1, 84, 8400), None, ModelMetadata())
    assert str(v8) == "yolov8-detect, 80 classes, from output shape"
    v5 = recognise_layout((1, 25200, 85), None, ModelMetadata())
    assert (v5.family, v5.classes, v5.channels_first) == ("yolov5", 80, False)
    # an ultralytics output already transposed to (batch, anchors, columns)
    t = recognise_layout((1, 8400, 6), None, ModelMetadata(task="detect", names=("a", "b")))
    assert (t.family, t.classes, t.channels_first) == ("yolov8", 2, False)


def test_metadata_of_both_exporters() -> None:
    onnx = from_onnx_props(
        {
            "task": "segment",
            "names": "{0: 'object'}",
            "imgsz": "[640, 640]",
            "batch": "1",
            "stride": "32",
            "args": "{'dynamic': False, 'nms': None}",
            "end2end": "False",
            "version": "8.4.190",
        }
    )
    assert onnx == ModelMetadata(
        ("object",), "segment", 32, (640, 640), 1, False, False, "ultralytics 8.4.190"
    )
    v5 = from_config_txt('{"shape": [1, 3, 640, 640], "stride": 32, "names": {"0": "grape", "1": "leaf"}}')
    assert (v5.names, v5.imgsz, v5.batch, v5.exporter, v5.task) == (
        ("grape", "leaf"),
        (640, 640),
        1,
        "yolov5",
        None,
    )
    assert from_config_txt("").empty and from_config_txt("not json").empty
    assert from_onnx_props({"names": "['a', 'b']"}).names == ("a", "b")
