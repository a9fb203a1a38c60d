"""Exception classes raised by the detector (:mod:`agrisort_logs.detect.yolo`).

Every one derives from :class:`DetectorError` and so from :class:`agrisort_logs.errors.AgrisortLogsError`;
those that come from a wrong flag (``--trust-model`` missing, a bad ``--imgsz``) are also
:class:`agrisort_logs.errors.UsageError`.
"""

from agrisort_logs.errors import AgrisortLogsError, UsageError

__all__ = [
    "CheckpointError",
    "DetectorDependencyError",
    "DetectorError",
    "DetectorInputError",
    "DetectorOptionError",
    "DetectorRunError",
    "ModelFileError",
    "ModelLayoutError",
    "UntrustedModelError",
]


class DetectorError(AgrisortLogsError):
    """Base class of the detector's errors."""


class DetectorDependencyError(DetectorError):
    """torch or onnxruntime, which running a model needs, is not installed."""


class ModelFileError(DetectorError):
    """A model file is missing, unreadable, or not a TorchScript, ONNX or PyTorch checkpoint file."""


class ModelLayoutError(ModelFileError):
    """A model's outputs are not a YOLOv5 or YOLOv8/11 detection layout this tool can decode."""


class CheckpointError(ModelFileError):
    """A trusted pickled checkpoint cannot be loaded: its code cannot be imported, or it holds no model."""


class UntrustedModelError(DetectorError, UsageError):
    """A pickled checkpoint was given without ``--trust-model`` (loading it runs code from the file)."""


class DetectorOptionError(DetectorError, UsageError):
    """A detector option (image size, threshold, classes, device) is wrong for the model."""


class DetectorInputError(DetectorError):
    """A frame handed to the detector is not an 8-bit grey, BGR or BGRA image."""


class DetectorRunError(DetectorError):
    """The model failed while running on a batch of frames."""
