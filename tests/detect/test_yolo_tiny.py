"""The YOLO detector on tiny models built here, whose outputs are known: layouts, letterbox, NMS, batches.

Each model outputs fixed candidate boxes in input pixels (YOLOv5 or YOLOv8 layout, with or without mask
coefficients and a prototypes output). Most scores are scaled by the input's red channel at the centre
(a red frame: 1, a blue one: 0, so a wrong channel order shows), and one score is the green channel of
the input's top-left pixel (the letterbox padding on a wide frame: 114 / 255).
"""

from __future__ import annotations

import json
import sys
import types
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agrisort_logs.detect.errors import CheckpointError, DetectorOptionError, DetectorRunError, ModelFileError
from agrisort_logs.detect.yolo import YoloDetector, load_detector

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

NAMES = ("a", "b")
PAD = 114 / 255
# candidates: centre x, centre y, width, height (input pixels), class, score
CANDIDATES = [
    (320, 320, 100, 60, 0, 0.9),  # 0
    (330, 322, 100, 60, 1, 0.8),  # 1: overlaps 0 (IoU 0.77), another class
    (100, 200, 40, 40, 0, 0.6),  # 2
    (102, 201, 40, 40, 0, 0.5),  # 3: overlaps 2 (IoU 0.86), the same class: always dropped
    (600, 160, 100, 80, 1, 0.7),  # 4: reaches into the top padding and past the right edge
    (400, 400, 50, 50, 0, 0.2),  # 5: below conf
    (500, 450, 20, 20, 1, None),  # 6: its score is the padding's green (114 / 255)
]
ANCHORS = 64  # the rest are zero-score anchors
# a 1280x720 frame in a 640 input: r = 0.5, padding top 140
WIDE = {
    0: ([540, 300, 740, 420], 0.9, "a"),
    1: ([560, 304, 760, 424], 0.8, "b"),
    2: ([160, 80, 240, 160], 0.6, "a"),
    4: ([1100, 0, 1280, 120], 0.7, "b"),
    6: ([980, 600, 1020, 640], PAD, "b"),
}


class Tiny(torch.nn.Module):  # type: ignore[misc]
    """Outputs CANDIDATES in the YOLOv5 or YOLOv8 layout, computed from the input as the docstring says."""

    def __init__(self, family: str, extra: int = 0, proto: bool = False, batch1: bool = False) -> None:
        super().__init__()
        head = 5 if family == "yolov5" else 4
        table = np.zeros((ANCHORS, head + len(NAMES) + extra), np.float32)
        by_red = np.zeros_like(table)
        by_green = np.zeros_like(table)
        for k, (cx, cy, w, h, c, score) in enumerate(CANDIDATES):
            table[k, :4] = cx, cy, w, h
            score_col = 4 if family == "yolov5" else head + c
            if family == "yolov5":
                table[k, head + c] = 1.0  # class score 1: the score is the objectness
            if score is None:
                by_green[k, score_col] = 1.0
            else:
                table[k, score_col] = score
                by_red[k, score_col] = 1.0
        table[:, head + len(NAMES) :] = 0.5  # mask coefficients: ignored
        self.register_buffer("table", torch.from_numpy(table * (1 - by_red)))
        self.register_buffer("red", torch.from_numpy(table * by_red))
        self.register_buffer("green", torch.from_numpy(by_green))
        self.channels_first = family == "yolov8"
        self.proto = proto
        self.batch1 = batch1  # traced with a constant batch of 1: runs no other batch

    def forward(self, x: Any) -> Any:
        red = x[:, 0, 320, 320].reshape(-1, 1, 1)
        green = x[:, 1, 0, 0].reshape(-1, 1, 1)
        out = self.table + self.red * red + self.green * green
        if self.channels_first:
            out = out.transpose(1, 2)
        if self.batch1:
            out = out.reshape(1, out.shape[1], out.shape[2])
        if self.proto:
            return out, x[:, :1, ::4, ::4].repeat(1, 32, 1, 1)
        return out


def ultralytics_meta(task: str, dynamic: bool) -> dict[str, Any]:
    return {
        "author": "Ultralytics",
        "version": "8.4.0",
        "task": task,
        "stride": 32,
        "batch": 1,
        "imgsz": [640, 640],
        "names": dict(enumerate(NAMES)),
        "args": {"batch": 1, "dynamic": dynamic},
    }


def export(
    model: Tiny,
    path: Path,
    meta: dict[str, Any] | None = None,
    dynamic: bool = True,
    dynamic_size: bool = False,
) -> Path:
    """Export to TorchScript (``.torchscript``) or ONNX (``.onnx``, by suffix), with the metadata."""
    x = torch.zeros(1, 3, 640, 640)
    if path.suffix == ".torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is deprecated, not gone
            traced = torch.jit.trace(model.eval(), x)
            extra = {"config.txt": json.dumps(meta)} if meta else {}
            torch.jit.save(traced, str(path), _extra_files=extra)
        return path
    onnx = pytest.importorskip("onnx")
    outputs = ["output0", "output1"] if model.proto else ["output0"]
    axes = {0: "batch", 2: "height", 3: "width"} if dynamic_size else {0: "batch"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model.eval(),
            (x,),
            str(path),
            dynamo=False,
            opset_version=17,
            input_names=["images"],
            output_names=outputs,
            dynamic_axes={"images": axes, **{o: {0: "batch"} for o in outputs}} if dynamic else None,
        )
    if meta:
        proto = onnx.load(str(path))
        for key, value in meta.items():
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, str(value)
        onnx.save(proto, str(path))
    return path


def frame(width: int, height: int, bgr: tuple[int, int, int]) -> np.ndarray:
    return np.full((height, width, 3), bgr, np.uint8)


RED, BLUE = (0, 0, 255), (255, 0, 0)


def check(det: YoloDetector, got: Any, wanted: list[int], table: dict[int, Any] = WIDE) -> None:
    expected = [table[k] for k in wanted]
    assert got.class_ids == [
        e[2] if det.layout.source == "metadata" else str(NAMES.index(e[2])) for e in expected
    ]
    np.testing.assert_allclose(got.boxes, np.array([e[0] for e in expected], float).reshape(-1, 4), atol=1e-4)
    np.testing.assert_allclose(got.scores, [e[1] for e in expected], atol=1e-6)
    assert got.boxes.dtype == np.float64 and got.scores.dtype == np.float64


CASES = {
    # name: (family, extra, proto, metadata task or None, layout)
    "v5": ("yolov5", 0, False, None, "yolov5-detect, 2 classes, from output shape"),
    "v5-meta": ("yolov5", 0, False, "yolov5", "yolov5-detect, 2 classes, from metadata"),
    "v5-seg": ("yolov5", 32, True, None, "yolov5-segment, 2 classes, from output shape"),
    "v8": ("yolov8", 0, False, None, "yolov8-detect, 2 classes, from output shape"),
    "v8-meta": ("yolov8", 0, False, "detect", "yolov8-detect, 2 classes, from metadata"),
    "v8-seg": ("yolov8", 32, True, None, "yolov8-segment, 2 classes, from output shape"),
    "v8-seg-meta": ("yolov8", 32, True, "segment", "yolov8-segment, 2 classes, from metadata"),
    "v8-seg-task-only": (
        "yolov8",
        32,
        False,
        "segment-no-names",
        "yolov8-segment, 2 classes, from output shape",
    ),
}


def build(tmp_path: Path, case: str, suffix: str, dynamic: bool = True) -> Path:
    family, extra, proto, task, _ = CASES[case]
    meta: dict[str, Any] | None = None
    if task == "yolov5":
        meta = {"stride": 32, "names": dict(enumerate(NAMES))}
    elif task == "segment-no-names":
        meta = {"task": "segment", "stride": 32, "imgsz": [640, 640], "args": {"dynamic": dynamic}}
    elif task is not None:
        meta = ultralytics_meta(task, dynamic)
    return export(Tiny(family, extra, proto, batch1=not dynamic), tmp_path / f"{case}{suffix}", meta, dynamic)


@pytest.mark.parametrize("suffix", [".torchscript", ".onnx"])
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.slow
def test_layouts_letterbox_and_nms(tmp_path: Path, case: str, suffix: str) -> None:
    det = load_detector(build(tmp_path, case, suffix))
    assert str(det.layout) == CASES[case][4]
    assert det.imgsz == (640, 640)
    [got] = det.detect([frame(1280, 720, RED)])
    check(det, got, [0, 1, 4, 2, 6])
    [agnostic] = load_detector(det.path, class_agnostic=True).detect([frame(1280, 720, RED)])
    check(det, agnostic, [0, 4, 2, 6])


@pytest.mark.parametrize("suffix", [".torchscript", ".onnx"])
def test_class_filter_and_thresholds(tmp_path: Path, suffix: str) -> None:
    path = build(tmp_path, "v8-meta", suffix)
    det = load_detector(path, classes=["b"])
    check(det, det.detect([frame(1280, 720, RED)])[0], [1, 4, 6])
    assert "classes b" in det.describe()
    check(det, load_detector(path, classes=[0]).detect([frame(1280, 720, RED)])[0], [0, 2])
    check(det, load_detector(path, conf=0.65).detect([frame(1280, 720, RED)])[0], [0, 1, 4])
    # an IoU threshold above the overlap of 2 and 3 keeps both
    [loose] = load_detector(path, iou=0.9).detect([frame(1280, 720, RED)])
    assert len(loose.scores) == 6
    unnamed = load_detector(build(tmp_path, "v8", suffix), classes=["1"])
    assert unnamed.names == ["0", "1"]
    check(unnamed, unnamed.detect([frame(1280, 720, RED)])[0], [1, 4, 6])


def test_square_frames_scale_up_and_no_padding(tmp_path: Path) -> None:
    det = load_detector(build(tmp_path, "v8-meta", ".onnx"))
    small = {}
    for k in (0, 1, 2, 4):
        cx, cy, w, h, c, score = CANDIDATES[k]
        xyxy = np.clip(np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]) / 2, 0, 320)
        small[k] = (xyxy.tolist(), score, NAMES[c])
    assert small[4][0] == [275, 60, 320, 100]
    # 320x320: r = 2, no padding, so the top-left pixel is red (green 0) and candidate 6 scores 0
    check(det, det.detect([frame(320, 320, RED)])[0], [0, 1, 4, 2], small)


def test_odd_padding_rounds_as_the_exporters(tmp_path: Path) -> None:
    det = load_detector(build(tmp_path, "v8-meta", ".onnx"))
    # 1280x722: resized to 640x361, dh = 139.5, so the padding is 139 rows on top and 140 below
    [got] = det.detect([frame(1280, 722, RED)])
    shifted = {
        k: ([x1, y1 + (140 - 139) * 2, x2, y2 + 2], s, n) for k, ([x1, y1, x2, y2], s, n) in WIDE.items()
    }
    shifted[4] = ([1100, 0, 1280, 122], 0.7, "b")
    check(det, got, [0, 1, 4, 2, 6], shifted)


@pytest.mark.parametrize("suffix", [".torchscript", ".onnx"])
@pytest.mark.slow
def test_batches_fixed_and_dynamic(tmp_path: Path, suffix: str, monkeypatch: pytest.MonkeyPatch) -> None:
    grey = np.full((720, 1280), 255, np.uint8)
    frames = [frame(1280, 720, RED), frame(1280, 720, BLUE), grey, grey[:, :, None]]
    for dynamic in (True, False):
        det = load_detector(build(tmp_path, "v8-seg-meta", suffix, dynamic=dynamic))
        assert det.fixed_batch == (None if dynamic else 1)
        assert ("dynamic batch" if dynamic else "fixed batch 1 (frames run one at a time)") in det.describe()
        calls: list[int] = []
        run = det.backend._run

        def counted(b: np.ndarray, first: bool, run: Any = run, calls: list[int] = calls) -> Any:
            calls.append(len(b))
            return run(b, first)

        monkeypatch.setattr(det.backend, "_run", counted)
        red, blue, grey2d, grey3d = det.detect(frames)
        assert calls == ([4] if dynamic else [1, 1, 1, 1])
        check(det, red, [0, 1, 4, 2, 6])
        check(det, blue, [6])  # the red channel is 0: only the padding's score is left
        check(det, grey2d, [0, 1, 4, 2, 6])
        check(det, grey3d, [0, 1, 4, 2, 6])
        assert det.detect([]) == []


def test_torchscript_batches_are_probed(tmp_path: Path) -> None:
    det = load_detector(export(Tiny("yolov8"), tmp_path / "m.torchscript"))
    assert det.fixed_batch is None and det.imgsz == (640, 640) and not det.imgsz_fixed
    assert "dynamic batch (one call per batch of frames, checked at load)" in det.describe()
    # metadata batch 1, static, but the trace reads its batch from the input: it runs batches
    static = export(Tiny("yolov8"), tmp_path / "s.torchscript", ultralytics_meta("detect", dynamic=False))
    assert load_detector(static).fixed_batch is None


def test_fixed_batch_of_two_pads_the_last_batch(tmp_path: Path) -> None:
    det = load_detector(build(tmp_path, "v8-meta", ".torchscript"))
    det.fixed_batch = 2
    results = det.detect([frame(1280, 720, RED), frame(1280, 720, BLUE), frame(1280, 720, RED)])
    assert [len(r.scores) for r in results] == [5, 1, 5]


def test_dynamic_input_size(tmp_path: Path) -> None:
    path = export(Tiny("yolov8"), tmp_path / "d.onnx", dynamic=True, dynamic_size=True)
    det = load_detector(path, imgsz=700)  # rounded up to the stride: 704
    assert det.imgsz == (704, 704) and not det.imgsz_fixed
    [got] = det.detect([frame(1280, 720, RED)])
    # r = 0.55, resized to 704x396, padding top round(154 - 0.1) = 154
    r, top = 0.55, 154
    cx, cy, w, h = CANDIDATES[0][:4]
    expected = [(cx - w / 2) / r, (cy - h / 2 - top) / r, (cx + w / 2) / r, (cy + h / 2 - top) / r]
    np.testing.assert_allclose(got.boxes[0], expected, atol=1e-4)
    assert load_detector(path).imgsz == (640, 640)
    assert load_detector(path, imgsz=(480, 600)).imgsz == (480, 608)


def test_imgsz_that_a_fixed_model_cannot_take(tmp_path: Path) -> None:
    with pytest.raises(DetectorOptionError, match="640x640 input only"):
        load_detector(build(tmp_path, "v8-meta", ".onnx"), imgsz=1280)
    assert load_detector(build(tmp_path, "v8-meta", ".onnx"), imgsz=640).imgsz_fixed


def test_options_are_checked(tmp_path: Path) -> None:
    path = build(tmp_path, "v8-meta", ".onnx")
    for kwargs, message in [
        ({"conf": 1.5}, "--conf must be between 0 and 1"),
        ({"iou": -0.1}, "--iou must be between 0 and 1"),
        ({"device": "gpu"}, "--device must be cpu, cuda or cuda:N"),
        ({"classes": ["zebra"]}, "no class 'zebra' \\(it has 0 'a', 1 'b'\\)"),
        ({"classes": [5]}, "no class 5"),
        ({"imgsz": 0}, "--imgsz must be one or two positive whole numbers"),
    ]:
        with pytest.raises(DetectorOptionError, match=message):
            load_detector(path, **kwargs)


def test_cuda_asked_for_without_one_runs_on_the_cpu(tmp_path: Path) -> None:
    ort = pytest.importorskip("onnxruntime")
    if torch.cuda.is_available() or "CUDAExecutionProvider" in ort.get_available_providers():
        pytest.skip("this machine has CUDA")
    for suffix in (".torchscript", ".onnx"):
        det = load_detector(build(tmp_path, "v8-meta", suffix), device="cuda")
        assert "cuda was asked for but" in det.describe() and "running on the CPU" in det.describe()
        assert det.backend.device in ("cpu", "CPUExecutionProvider")
        assert len(det.detect([frame(1280, 720, RED)])[0].scores) == 5


@pytest.fixture
def fake_module(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """A module, importable until the test removes it, that holds a model class (as training code would)."""
    module = types.ModuleType("agrisort_fake_training")
    module.Tiny = type("Tiny", (Tiny,), {"__module__": module.__name__})  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, module.__name__, module)
    return module


def test_trusted_checkpoint(tmp_path: Path, fake_module: types.ModuleType) -> None:
    model = fake_module.Tiny("yolov8", 32, True)
    model.names = dict(enumerate(NAMES))
    model.stride = torch.tensor([8.0, 16.0, 32.0])
    path = tmp_path / "best.pt"
    torch.save({"model": model, "ema": None, "train_args": {"task": "segment", "imgsz": 640}}, path)
    det = load_detector(path, trust_model=True)
    assert str(det.layout) == "yolov8-segment, 2 classes, from metadata"
    assert det.fixed_batch is None and det.backend.format == "checkpoint"
    check(det, det.detect([frame(1280, 720, RED)])[0], [0, 1, 4, 2, 6])


def test_trusted_checkpoint_whose_class_cannot_be_imported(
    tmp_path: Path, fake_module: types.ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "best.pt"
    torch.save({"model": fake_module.Tiny("yolov8")}, path)
    monkeypatch.delitem(sys.modules, fake_module.__name__)
    with pytest.raises(CheckpointError, match=r"needs the module agrisort_fake_training.*install the code"):
        load_detector(path, trust_model=True)
    torch.save({"model": Tiny("yolov8").state_dict()}, tmp_path / "weights.pt")
    with pytest.raises(CheckpointError, match="holds no model"):
        load_detector(tmp_path / "weights.pt", trust_model=True)


def test_models_that_fail_to_run(tmp_path: Path) -> None:
    # metadata says 320x320, but the model reads pixel (320, 320): it cannot run on its own input size
    meta = {**ultralytics_meta("detect", dynamic=False), "imgsz": [320, 320]}
    with pytest.raises(ModelFileError, match=r"does not run on a \(1, 3, 320, 320\) input: torch: "):
        load_detector(export(Tiny("yolov8"), tmp_path / "small.torchscript", meta))
    onnx = load_detector(build(tmp_path, "v8-meta", ".onnx", dynamic=False))
    with pytest.raises(DetectorRunError, match="onnxruntime: "):
        onnx.backend.run(np.zeros((2, 3, 640, 640), np.float32))
    ts = load_detector(build(tmp_path, "v8-meta", ".torchscript", dynamic=False))
    assert ts.fixed_batch == 1
    ts.fixed_batch = 2
    with pytest.raises(DetectorRunError, match=r"v8-meta.torchscript: the model failed on a batch: torch: "):
        ts.detect([frame(1280, 720, RED)])
