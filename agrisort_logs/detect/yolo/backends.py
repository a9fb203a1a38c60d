"""Opening a model file and running it: TorchScript on torch, ONNX on onnxruntime, trusted checkpoints.

torch and onnxruntime are the ``detect`` extra: they are imported when a model is opened, and their
absence is a :class:`DetectorDependencyError` that names the extra. A pickled checkpoint (a ``.pt``
training file) runs code from the file when it is loaded, so it is refused unless the caller trusts it.
"""

from __future__ import annotations

import importlib
import json
import pickle
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.detect.errors import (
    CheckpointError,
    DetectorDependencyError,
    DetectorRunError,
    ModelFileError,
    UntrustedModelError,
)
from agrisort_logs.detect.yolo.metadata import ModelMetadata, from_config_txt, from_onnx_props

__all__ = ["Backend", "ModelFormat", "import_runtime", "open_model", "sniff_format"]

ModelFormat = Literal["torchscript", "onnx", "checkpoint"]

INSTALL_HINT = "pip install 'agrisort-logs[detect]'"


def import_runtime(name: Literal["torch", "onnxruntime"]) -> Any:
    """Import torch or onnxruntime (the ``detect`` extra), loosely typed.

    Raises:
        DetectorDependencyError: It is not installed (or cannot be imported).
    """
    try:
        return importlib.import_module(name)
    except ImportError as err:
        what = "TorchScript models and checkpoints" if name == "torch" else "ONNX models"
        raise DetectorDependencyError(
            f"running {what} needs {name}, which is not installed: {INSTALL_HINT}"
        ) from err


def sniff_format(path: Path) -> ModelFormat:
    """What kind of model file ``path`` is, from its contents (an ONNX file also from its suffix).

    Raises:
        ModelFileError: It is missing, unreadable, or none of the three.
    """
    if not path.exists():
        raise ModelFileError(f"{path}: no such model file")
    if path.is_dir():
        raise ModelFileError(
            f"{path}: is a folder; a model is one TorchScript (.torchscript) or ONNX (.onnx) file"
        )
    try:
        with path.open("rb") as f:
            head = f.read(8)
        names = zipfile.ZipFile(path).namelist() if zipfile.is_zipfile(path) else None
    except (OSError, zipfile.BadZipFile) as err:
        raise ModelFileError(f"{path}: cannot read the model file: {err}") from err
    if names is not None:
        if any("/code/" in n or n.endswith("/constants.pkl") for n in names):
            return "torchscript"
        if any(n == "data.pkl" or n.endswith("/data.pkl") for n in names):
            return "checkpoint"
        raise ModelFileError(
            f"{path}: a zip archive that is neither a TorchScript export nor a PyTorch checkpoint"
        )
    if head[:1] == b"\x80":  # a pickle (protocol 2 and later): torch.save's legacy format
        return "checkpoint"
    if path.suffix.lower() == ".onnx" or head[:1] == b"\x08":  # an ONNX ModelProto begins with ir_version
        return "onnx"
    raise ModelFileError(
        f"{path}: not a TorchScript (.torchscript), ONNX (.onnx) or PyTorch checkpoint (.pt) file"
    )


@dataclass
class Backend:
    """An opened model, ready to run on batches.

    Attributes:
        format: The kind of file.
        runtime: What runs it, with its version (``torch 2.13.0``, ``onnxruntime 1.32.0``).
        device: Where it runs: a torch device (``cpu``, ``cuda:0``) or the onnxruntime provider used.
        metadata: What the file says of itself.
        input_shape: The input's (batch, channels, rows, columns), None where a dimension is dynamic;
            None where the file does not say (TorchScript, checkpoints).
        notes: Remarks for the summary (a GPU asked for but not available).
    """

    format: ModelFormat
    runtime: str
    device: str
    metadata: ModelMetadata
    input_shape: tuple[int | None, ...] | None
    notes: list[str]
    _run: Any

    def run(self, batch: NDArray[np.float32], first_only: bool = True) -> list[NDArray[np.float32]]:
        """The model's outputs (only the first with ``first_only``) on a (B, 3, rows, columns) batch.

        Raises:
            DetectorRunError: The model fails on it.
        """
        return self._run(batch, first_only)  # type: ignore[no-any-return]


def open_model(path: Path, device: str, trust_model: bool) -> Backend:
    """Open the model file at ``path`` to run on ``device`` (``cpu``, ``cuda`` or ``cuda:N``).

    Raises:
        ModelFileError: The file is missing, unreadable or not a model.
        UntrustedModelError: It is a pickled checkpoint and ``trust_model`` is false.
        CheckpointError: A trusted checkpoint's code cannot be imported, or it holds no model.
        DetectorDependencyError: torch or onnxruntime is not installed.
    """
    kind = sniff_format(path)
    if kind == "onnx":
        return _open_onnx(path, device)
    if kind == "torchscript":
        return _open_torchscript(path, device)
    if not trust_model:
        raise UntrustedModelError(
            f"{path} is a pickled PyTorch checkpoint, and loading one runs code from the file: export it to "
            "TorchScript or ONNX (docs/model.md says how), or pass --trust-model if you trust the file"
        )
    return _open_checkpoint(path, device)


def _torch_device(torch: Any, device: str, notes: list[str]) -> str:
    if device == "cpu":
        return "cpu"
    index = int(device.partition(":")[2] or 0)
    count = int(torch.cuda.device_count()) if torch.cuda.is_available() else 0
    if index < count:
        return f"cuda:{index}"
    why = f"torch {torch.__version__} sees {count} CUDA devices"
    notes.append(f"{device} was asked for but {why}: running on the CPU")
    return "cpu"


def _flatten(out: Any) -> list[Any]:
    if isinstance(out, (tuple, list)):
        return [t for item in out for t in _flatten(item)]
    if isinstance(out, dict):
        return [t for item in out.values() for t in _flatten(item)]
    return [out] if hasattr(out, "shape") else []


def _torch_runner(torch: Any, module: Any, device: str) -> Any:
    first = next(iter(module.parameters()), None)
    half = first is not None and first.dtype == torch.float16  # a half-precision export (on a GPU)

    def run(batch: NDArray[np.float32], first_only: bool) -> list[NDArray[np.float32]]:
        try:
            with torch.inference_mode():
                x = torch.from_numpy(batch).to(device)
                outputs = _flatten(module(x.half() if half else x))
                if first_only:
                    outputs = outputs[:1]
                return [t.detach().float().cpu().numpy() for t in outputs]
        except (RuntimeError, ValueError, TypeError, IndexError) as err:  # torch.jit.Error is a RuntimeError
            raise DetectorRunError(f"torch: {_first_line(err)}") from err

    return run


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _open_torchscript(path: Path, device: str) -> Backend:
    torch = import_runtime("torch")
    notes: list[str] = []
    dev = _torch_device(torch, device, notes)
    extra = {"config.txt": ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is deprecated in 2.10+, not gone
            module = torch.jit.load(str(path), map_location=dev, _extra_files=extra)
    except (RuntimeError, ValueError, OSError) as err:
        raise ModelFileError(f"{path}: cannot load the TorchScript file: {_first_line(err)}") from err
    module.eval()
    meta = from_config_txt(extra["config.txt"])
    runtime = f"torch {torch.__version__}"
    return Backend("torchscript", runtime, dev, meta, None, notes, _torch_runner(torch, module, dev))


def _open_onnx(path: Path, device: str) -> Backend:
    ort = import_runtime("onnxruntime")
    notes: list[str] = []
    providers: list[Any] = ["CPUExecutionProvider"]
    if device.startswith("cuda"):
        if "CUDAExecutionProvider" in ort.get_available_providers():
            index = int(device.partition(":")[2] or 0)
            providers.insert(0, ("CUDAExecutionProvider", {"device_id": index}))
        else:
            notes.append(
                f"{device} was asked for but onnxruntime {ort.__version__} has no CUDAExecutionProvider "
                "(install onnxruntime-gpu): running on the CPU"
            )
    try:
        session = ort.InferenceSession(str(path), providers=providers)
    except Exception as err:  # onnxruntime's own classes (InvalidProtobuf, Fail...) derive from Exception
        raise ModelFileError(f"{path}: cannot load the ONNX file: {_first_line(err)}") from err
    used = session.get_providers()[0]
    if device.startswith("cuda") and used != "CUDAExecutionProvider" and not notes:
        notes.append(f"{device} was asked for but onnxruntime could not start CUDA: running on the CPU")
    meta = from_onnx_props(dict(session.get_modelmeta().custom_metadata_map))
    inp = session.get_inputs()[0]
    shape = tuple(d if isinstance(d, int) and d > 0 else None for d in inp.shape)
    name, first_output = inp.name, session.get_outputs()[0].name
    half = inp.type == "tensor(float16)"  # a half-precision export

    def run(batch: NDArray[np.float32], first_only: bool) -> list[NDArray[np.float32]]:
        try:
            outputs = session.run(
                [first_output] if first_only else None, {name: batch.astype(np.float16) if half else batch}
            )
        except Exception as err:  # onnxruntime's own classes (InvalidArgument, Fail...) derive from Exception
            raise DetectorRunError(f"onnxruntime: {_first_line(err)}") from err
        return [np.asarray(o, dtype=np.float32) for o in outputs]

    return Backend("onnx", f"onnxruntime {ort.__version__}", used, meta, shape, notes, run)


def _open_checkpoint(path: Path, device: str) -> Backend:
    torch = import_runtime("torch")
    try:
        ckpt = torch.load(str(path), map_location="cpu", weights_only=False)
    except ImportError as err:  # ModuleNotFoundError: the pickle names a module that is not there
        raise CheckpointError(
            f"{path}: the checkpoint's model needs the module {getattr(err, 'name', None) or err}, which "
            "cannot be imported: install the code that trained it (ultralytics for YOLOv8/11, the yolov5 "
            "repository on PYTHONPATH for YOLOv5), or export the model to TorchScript or ONNX"
        ) from err
    except AttributeError as err:  # "Can't get attribute 'X' on <module ...>": the class has moved
        raise CheckpointError(f"{path}: the checkpoint's model class cannot be found: {err}") from err
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError) as err:
        raise ModelFileError(f"{path}: cannot load the checkpoint: {err}") from err
    module = _checkpoint_module(torch, ckpt)
    if module is None:
        raise CheckpointError(
            f"{path}: the checkpoint holds no model (a torch.nn.Module, alone or under 'ema' or 'model'); "
            "a state_dict alone cannot be run without the code that built the network"
        )
    notes: list[str] = []
    dev = _torch_device(torch, device, notes)
    module = module.float().to(dev).eval()
    meta = _checkpoint_metadata(ckpt, module)
    runtime = f"torch {torch.__version__}"
    return Backend("checkpoint", runtime, dev, meta, None, notes, _torch_runner(torch, module, dev))


def _checkpoint_module(torch: Any, ckpt: Any) -> Any:
    if isinstance(ckpt, torch.nn.Module):
        return ckpt
    if isinstance(ckpt, dict):
        for key in ("ema", "model"):  # as ultralytics and YOLOv5 load them: the EMA weights first
            if isinstance(ckpt.get(key), torch.nn.Module):
                return ckpt[key]
    return None


def _checkpoint_metadata(ckpt: Any, module: Any) -> ModelMetadata:
    """What an ultralytics or YOLOv5 training checkpoint says: class names, stride, task, image size."""
    args = ckpt.get("train_args") if isinstance(ckpt, dict) else None
    if not isinstance(args, dict):
        args = getattr(module, "args", None)
    if not isinstance(args, dict):
        args = {}
    values: dict[str, Any] = {"dynamic": True}  # an eager module takes any batch and image size
    names = getattr(module, "names", None)
    if isinstance(names, (dict, list, tuple)):
        values["names"] = names
    stride = getattr(module, "stride", None)
    if stride is not None and hasattr(stride, "max"):
        values["stride"] = int(stride.max())
    if "task" in args:
        values["task"] = args["task"]
    if isinstance(args.get("imgsz"), (int, list, tuple)):
        values["imgsz"] = args["imgsz"]
    return from_config_txt(json.dumps(values, default=str))
