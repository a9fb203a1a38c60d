"""MOTChallenge-format sequences: seqinfo.ini, img1/, det/det.txt, and tracker results."""

from __future__ import annotations

import configparser
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import DetectionFileError, OutputError, SequenceError

__all__ = [
    "FrameDetections",
    "ResultRow",
    "SequenceInfo",
    "find_sequences",
    "frame_paths",
    "read_detections",
    "read_results",
    "read_sequence_info",
    "write_results",
]

ResultRow = tuple[int, int, float, float, float, float, float]
"""frame (1-based), track id, x, y, w, h (top-left origin, pixels), score."""


@dataclass(frozen=True)
class SequenceInfo:
    """What seqinfo.ini says about a sequence.

    Attributes:
        name: Sequence name (the folder's name when seqinfo.ini has none).
        path: The sequence folder.
        frame_rate: Frames per second.
        length: Number of frames.
        width: Image width in pixels.
        height: Image height in pixels.
        im_dir: Image folder, relative to ``path``.
        im_ext: Image file extension, with the dot.
    """

    name: str
    path: Path
    frame_rate: float
    length: int
    width: int
    height: int
    im_dir: str = "img1"
    im_ext: str = ".jpg"


@dataclass(frozen=True)
class FrameDetections:
    """The detections of one frame.

    Attributes:
        boxes: (N, 4) [x1, y1, x2, y2] in pixels.
        scores: (N,) scores.
    """

    boxes: NDArray[np.float64]
    scores: NDArray[np.float64]

    @staticmethod
    def empty() -> FrameDetections:
        """No detections."""
        return FrameDetections(np.zeros((0, 4)), np.zeros(0))


def read_sequence_info(seq: Path) -> SequenceInfo:
    """Read ``seq/seqinfo.ini``.

    Raises:
        SequenceError: The file is missing or lacks a required key.
    """
    ini = seq / "seqinfo.ini"
    if not ini.is_file():
        raise SequenceError(
            f"{ini}: not found; a MOT sequence folder needs seqinfo.ini, img1/ and det/det.txt"
        )
    parser = configparser.ConfigParser()
    try:
        parser.read(ini, encoding="utf-8")
        sec = parser["Sequence"]
        return SequenceInfo(
            name=sec.get("name", seq.name) or seq.name,
            path=seq,
            frame_rate=float(sec["frameRate"]),
            length=int(sec["seqLength"]),
            width=int(sec["imWidth"]),
            height=int(sec["imHeight"]),
            im_dir=sec.get("imDir", "img1"),
            im_ext=sec.get("imExt", ".jpg"),
        )
    except (configparser.Error, KeyError, ValueError) as err:
        raise SequenceError(
            f"{ini}: malformed ({err}); it needs a [Sequence] section with "
            "frameRate, seqLength, imWidth, imHeight"
        ) from err


def find_sequences(paths: Iterable[Path]) -> list[Path]:
    """Expand each path into sequence folders: a sequence itself, or a folder of sequences.

    Raises:
        SequenceError: A path is neither.
    """
    out: list[Path] = []
    for p in paths:
        if (p / "seqinfo.ini").is_file():
            out.append(p)
            continue
        subs = sorted(c for c in p.iterdir() if (c / "seqinfo.ini").is_file()) if p.is_dir() else []
        if not subs:
            raise SequenceError(f"{p}: not a MOT sequence (no seqinfo.ini) nor a folder of sequences")
        out.extend(subs)
    return out


def frame_paths(info: SequenceInfo) -> list[Path]:
    """Paths of the sequence's images, frame 1 first (000001.jpg, ...)."""
    folder = info.path / info.im_dir
    return [folder / f"{k:06d}{info.im_ext}" for k in range(1, info.length + 1)]


def read_detections(path: Path, length: int | None = None) -> dict[int, FrameDetections]:
    """Read a MOT det.txt (frame, id, x, y, w, h, score, ...), keyed by 1-based frame.

    Args:
        path: The file.
        length: When given, frames beyond it are an error.

    Raises:
        DetectionFileError: The file is missing or a line is malformed.
    """
    if not path.is_file():
        raise DetectionFileError(f"{path}: detection file not found")
    try:
        raw = np.loadtxt(path, delimiter=",", ndmin=2, dtype=np.float64, usecols=range(7))
    except (ValueError, IndexError) as err:
        raise DetectionFileError(
            f"{path}: malformed ({err}); expected lines frame,id,x,y,w,h,score[,...]"
        ) from err
    if raw.size == 0:
        return {}
    frames = raw[:, 0]
    if np.any(frames < 1) or np.any(frames != np.round(frames)):
        raise DetectionFileError(f"{path}: frame numbers must be whole numbers >= 1")
    if length is not None and frames.max() > length:
        raise DetectionFileError(
            f"{path}: frame {int(frames.max())} is beyond the sequence's {length} frames"
        )
    order = np.argsort(frames, kind="stable")
    raw = raw[order]
    boxes = np.concatenate([raw[:, 2:4], raw[:, 2:4] + raw[:, 4:6]], axis=1)
    out: dict[int, FrameDetections] = {}
    uniq, start = np.unique(raw[:, 0].astype(np.int64), return_index=True)
    ends = [*start[1:], len(raw)]
    for f, a, b in zip(uniq, start, ends, strict=True):
        out[int(f)] = FrameDetections(boxes[a:b], raw[a:b, 6].copy())
    return out


def read_results(path: Path) -> NDArray[np.float64]:
    """Read a MOT results file as an (N, 7) array: frame, id, x, y, w, h, score."""
    try:
        return np.loadtxt(path, delimiter=",", ndmin=2, dtype=np.float64, usecols=range(7)).reshape(-1, 7)
    except (OSError, ValueError) as err:
        raise SequenceError(f"{path}: cannot read MOT results ({err})") from err


def _atomic_write(path: Path, lines: Iterator[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.writelines(lines)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_results(path: Path, rows: Sequence[ResultRow]) -> None:
    """Write tracker results in MOT format, sorted by frame then id, whole or not at all.

    Each line is ``frame,id,x,y,w,h,score,-1,-1,-1``.

    Raises:
        OutputError: The file cannot be written.
    """
    ordered = sorted(rows, key=lambda r: (r[0], r[1]))
    try:
        _atomic_write(
            path,
            (
                f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.4f},-1,-1,-1\n"
                for f, i, x, y, w, h, s in ordered
            ),
        )
    except OSError as err:
        raise OutputError(f"{path}: cannot write results ({err}); check the --out folder") from err
