"""What makes a finished recording's outputs current: a fingerprint of its input and of the settings.

The input part hashes each file's size, modification time and first and last MiB (cheap for recordings
of several GB; a ROS 2 bag folder: every file in it); the settings part hashes the process options that
change the outputs (tracker configuration, row options, topics, detection files, with the files they
name fingerprinted the same way) and the software version. After a recording's output folder is
installed, its fingerprint goes into a sidecar file ``OUT/.batch/<name>.json`` (outside the output
folder, which must hold only the outputs); a later batch skips the recording when the outputs are all
there and the fingerprint is the same.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

from agrisort_logs import __version__
from agrisort_logs.files import write_atomic
from agrisort_logs.pipeline.process import ProcessOptions

__all__ = [
    "SAMPLE_BYTES",
    "STATE_DIR",
    "Fingerprint",
    "file_fingerprint",
    "fingerprint",
    "outputs_complete",
    "read_sidecar",
    "sidecar_path",
    "write_sidecar",
]

SAMPLE_BYTES = 1 << 20
"""How much of each end of a file is hashed."""
STATE_DIR = ".batch"
"""The batch's own folder in OUT: sidecars and attempt logs (hidden: never taken for an output)."""
_NOT_OUTPUTS = ("progress", "decode_workers")  # options that change how fast, not what is written


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_fingerprint(path: Path) -> dict[str, Any]:
    """Size, modification time and a hash of the first and last :data:`SAMPLE_BYTES` of a file.

    A file that cannot be read is fingerprinted by its error, so that it never matches a readable one.
    """
    try:
        st = path.stat()
        h = hashlib.sha256()
        with path.open("rb") as fh:
            h.update(fh.read(SAMPLE_BYTES))
            if st.st_size > SAMPLE_BYTES:
                fh.seek(max(SAMPLE_BYTES, st.st_size - SAMPLE_BYTES))
                h.update(fh.read(SAMPLE_BYTES))
    except OSError as err:
        return {"error": err.strerror or str(err)}
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sample_sha256": h.hexdigest()}


def _input_parts(path: Path) -> dict[str, Any]:
    if not path.is_dir():
        return {path.name: file_fingerprint(path)}
    files = sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith("."))
    return {str(p.relative_to(path)): file_fingerprint(p) for p in files}


def _plain(value: Any) -> Any:
    """Settings as JSON values, each file named replaced by its path and fingerprint."""
    if isinstance(value, Path):
        return {"path": str(value), "file": file_fingerprint(value)}
    if is_dataclass(value) and not isinstance(value, type):
        return _plain({k: getattr(value, k) for k in asdict(value)})
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return repr(value)


@dataclass(frozen=True)
class Fingerprint:
    """A recording's input hash and the settings hash it was (or is to be) processed with.

    Attributes:
        input: The hash of the recording's files (their sizes, times and sampled bytes).
        settings: The hash of the settings that change the outputs, and of the software version.
        input_bytes: The recording's size (all its files): the batch starts the largest first. Not
            part of the comparison (``input`` covers the sizes).
    """

    input: str
    settings: str
    input_bytes: int = 0

    def as_dict(self) -> dict[str, str]:
        """The fingerprint as JSON values."""
        return {"input": self.input, "settings": self.settings}

    def differs(self, stored: Any) -> str:
        """Why a stored fingerprint does not match ("" when it does)."""
        if not isinstance(stored, dict):
            return "no fingerprint from an earlier run"
        if stored.get("input") != self.input:
            return "the recording changed"
        if stored.get("settings") != self.settings:
            return "the settings or the software version changed"
        return ""


def fingerprint(path: Path, options: ProcessOptions) -> Fingerprint:
    """The fingerprint of processing ``path`` with ``options`` with this software version."""
    settings = {k: _plain(getattr(options, k)) for k in sorted(asdict(options)) if k not in _NOT_OUTPUTS}
    settings["software_version"] = __version__
    parts = _input_parts(path)
    return Fingerprint(
        input=_sha(json.dumps(parts, sort_keys=True).encode()),
        settings=_sha(json.dumps(settings, sort_keys=True, default=str).encode()),
        input_bytes=sum(int(p.get("size", 0)) for p in parts.values()),
    )


def sidecar_path(out: Path, name: str) -> Path:
    """Where the fingerprint of ``OUT/<name>`` is kept."""
    return out / STATE_DIR / f"{name}.json"


def read_sidecar(out: Path, name: str) -> dict[str, Any] | None:
    """The sidecar of ``OUT/<name>`` (None when missing or unreadable: the recording is done again)."""
    try:
        data = json.loads(sidecar_path(out, name).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def write_sidecar(out: Path, name: str, data: dict[str, Any]) -> None:
    """Write the sidecar of ``OUT/<name>`` whole or not at all.

    Raises:
        OutputError: It cannot be written.
    """
    write_atomic(sidecar_path(out, name), json.dumps(data, indent=2, default=str) + "\n", what="batch state")


def outputs_complete(folder: Path) -> bool:
    """Whether a recording's output folder holds its summary and every output the summary lists."""
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    outputs = summary.get("outputs") if isinstance(summary, dict) else None
    if not isinstance(outputs, dict) or not outputs:
        return False
    return all(isinstance(p, str) and os.path.isfile(folder / Path(p).name) for p in outputs.values())
