"""MOTChallenge-format sequences: seqinfo.ini, img1/, det/det.txt, and tracker results."""

from __future__ import annotations

import configparser
import logging
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import DetectionFileError, SequenceError
from agrisort_logs.files import write_atomic
from tracker.boxes import xywh_to_xyxy

__all__ = [
    "MAX_FRAME",
    "MAX_TRACK_ID",
    "MOT_COLUMNS",
    "FrameDetections",
    "MotDialect",
    "MotFormatError",
    "MotRows",
    "ResultRow",
    "SequenceInfo",
    "find_sequences",
    "frame_paths",
    "parse_mot_rows",
    "read_detections",
    "read_results",
    "read_sequence_info",
    "write_results",
]

log = logging.getLogger(__name__)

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


MAX_FRAME = 10_000_000
"""The highest frame number a MOT file may name (four days at 30 fps); scorers size arrays by it."""
MAX_TRACK_ID = 2**31 - 1
"""The highest track id a MOT file may name (a 32-bit id)."""
MOT_COLUMNS = 7
"""Leading columns every MOT row has and :func:`parse_mot_rows` reads: frame, id, x, y, w, h, conf/score."""

MotDialect = Literal["comma", "comma-or-space"]
"""How a MOT text file separates its fields (see :func:`parse_mot_rows`)."""

_DELIMITER = ","
_SEPARATOR_RUN = re.compile(r"[,\s]+")


class MotFormatError(ValueError):
    """A row of a MOT text file has too few columns or a non-numeric value in its first seven.

    Callers of :func:`parse_mot_rows` turn it into their own error class; ``str(err)`` is numpy's
    description of the problem (``"could not convert string 'x' to float64 at row 0, column 3."``).

    Attributes:
        line: 1-based line number of the bad row in the file.
        columns: How many fields the bad row has when it has too few, else None (a value is not a number).
        before: The rows of the file before the bad one, all well formed.
    """

    def __init__(self, message: str, *, line: int, columns: int | None, before: MotRows) -> None:
        super().__init__(message)
        self.line = line
        self.columns = columns
        self.before = before


@dataclass(frozen=True)
class MotRows:
    """The rows of a MOT text file, as read by :func:`parse_mot_rows`.

    Attributes:
        values: (N, 7) float64: frame, id, x, y, w, h, conf/score of each row, in file order.
        line_numbers: (N,) int64: the 1-based line of each row in the file (blank lines have no row).
        texts: Each row's text with its fields separated by single commas: a comment removed
            (``"comma"``), or surrounding whitespace, trailing commas and the original separators
            replaced (``"comma-or-space"``).
    """

    values: NDArray[np.float64]
    line_numbers: NDArray[np.int64]
    texts: list[str]

    def fields(self, row: int) -> list[str]:
        """Return the fields of row ``row`` (0-based) as written in the file, all columns.

        Args:
            row: Index into :attr:`values`.

        Returns:
            The row's fields, unconverted (``["1", "-1", "10.5", ...]``).
        """
        return self.texts[row].split(_DELIMITER)


def _tokenise(text: str, dialect: MotDialect) -> tuple[list[str], NDArray[np.int64]]:
    """Reduce each data line of ``text`` to comma-separated fields; return them and their line numbers."""
    if dialect == "comma":
        # np.loadtxt's rules: "#" starts a comment, a line empty after that is skipped (\r\n and \r
        # were turned into \n when reading).
        lines = text.split("\n")
        if "#" in text:
            lines = [line.partition("#")[0] for line in lines]
    else:
        # Any run of commas and whitespace separates fields; surrounding whitespace and trailing commas go.
        lines = [_SEPARATOR_RUN.sub(_DELIMITER, line.strip().rstrip(",")) for line in text.splitlines()]
    texts = [line for line in lines if line]
    if len(texts) == len(lines) or (len(texts) == len(lines) - 1 and not lines[-1]):
        return texts, np.arange(1, len(texts) + 1, dtype=np.int64)
    return texts, np.array([k for k, line in enumerate(lines, start=1) if line], dtype=np.int64)


def _to_numbers(texts: list[str]) -> NDArray[np.float64]:
    """Convert the first seven fields of comma-separated rows (numpy's C parser: one pass, no Python loop)."""
    if not texts:
        return np.zeros((0, MOT_COLUMNS))
    return np.loadtxt(
        texts, delimiter=_DELIMITER, comments=None, ndmin=2, dtype=np.float64, usecols=range(MOT_COLUMNS)
    )


def parse_mot_rows(path: Path, dialect: MotDialect = "comma") -> MotRows:
    """Read a MOT text file (det.txt, gt.txt, tracker results): the one parser of MOT rows.

    Every row needs at least seven fields, the first seven numbers (``frame,id,x,y,w,h,conf``); later
    fields are kept unconverted. Blank lines are skipped. What the numbers mean (whole frames, ids >= 0,
    ...) is the caller's to check.

    Args:
        path: The file (UTF-8 text).
        dialect: ``"comma"``: fields separated by single commas (an empty field is an error), ``#``
            starts a comment, whitespace around a number is allowed; the MOTChallenge format that
            det.txt and tracker results use. ``"comma-or-space"``: any run of commas and whitespace
            separates fields, trailing commas are ignored and there are no comments; ground truth as
            py-motmetrics and other tools write it.

    Returns:
        The rows, in file order.

    Raises:
        MotFormatError: A row has fewer than seven fields or a non-numeric value in its first seven
            (the first such row in the file).
        OSError: The file cannot be read.
        UnicodeDecodeError: The file is not UTF-8.
    """
    texts, numbers = _tokenise(path.read_text(encoding="utf-8"), dialect)
    try:
        values = _to_numbers(texts)
    except ValueError as err:
        raise _locate(err, texts, numbers) from err
    return MotRows(values, numbers, texts)


def _locate(err: ValueError, texts: list[str], numbers: NDArray[np.int64]) -> MotFormatError:
    """Find the first row that numpy rejected (by bisection; rows convert independently)."""
    good, bad = 0, len(texts)  # texts[:good] converts, texts[:bad] does not
    before = np.zeros((0, MOT_COLUMNS))
    while bad - good > 1:
        mid = (good + bad) // 2
        try:
            values = _to_numbers(texts[:mid])
        except ValueError:
            bad = mid
        else:
            good, before = mid, values
    row = good
    fields = texts[row].count(_DELIMITER) + 1
    return MotFormatError(
        str(err),
        line=int(numbers[row]),
        columns=fields if fields < MOT_COLUMNS else None,
        before=MotRows(before, numbers[:row], texts[:row]),
    )


def read_detections(
    path: Path, length: int | None = None, dropped: dict[str, int] | None = None
) -> dict[int, FrameDetections]:
    """Read a MOT det.txt (frame, id, x, y, w, h, score, ...), keyed by 1-based frame.

    Rows the tracker cannot use (a value in the first seven columns that is not a finite number, or a
    width or height <= 0) are dropped with one warning naming the file, how many and their first lines.

    Args:
        path: The file.
        length: When given, frames beyond it are an error.
        dropped: When given, the rows dropped are added to it, by reason ("not finite", "empty or
            negative size", as :data:`agrisort_logs.detect.validate.DROP_REASONS` names them).

    Returns:
        Frame -> its detections, boxes as [x1, y1, x2, y2]; frames without detections are absent.

    Raises:
        DetectionFileError: The file is missing or a line is malformed.
    """
    if not path.is_file():
        raise DetectionFileError(f"{path}: detection file not found")
    try:
        rows = parse_mot_rows(path)
    except (ValueError, IndexError) as err:
        raise DetectionFileError(
            f"{path}: malformed ({err}); expected lines frame,id,x,y,w,h,score[,...]"
        ) from err
    raw = _usable_detections(path, rows, {} if dropped is None else dropped)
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
    boxes = xywh_to_xyxy(raw[:, 2:6])
    out: dict[int, FrameDetections] = {}
    uniq, start = np.unique(raw[:, 0].astype(np.int64), return_index=True)
    ends = [*start[1:], len(raw)]
    for f, a, b in zip(uniq, start, ends, strict=True):
        out[int(f)] = FrameDetections(boxes[a:b], raw[a:b, 6].copy())
    return out


_LINES_NAMED = 5
"""How many line numbers of dropped rows a warning names."""


def _usable_detections(path: Path, rows: MotRows, dropped: dict[str, int]) -> NDArray[np.float64]:
    """The rows with finite values and a positive width and height; warn once about the others."""
    raw = rows.values
    bad = ~np.isfinite(raw).all(axis=1)
    with np.errstate(invalid="ignore"):
        empty = ~bad & (~(raw[:, 4] > 0) | ~(raw[:, 5] > 0))
    for reason, n in (("not finite", int(bad.sum())), ("empty or negative size", int(empty.sum()))):
        if n:
            dropped[reason] = dropped.get(reason, 0) + n
    bad |= empty
    if not bad.any():
        return raw
    lines = rows.line_numbers[bad]
    named = ", ".join(str(int(n)) for n in lines[:_LINES_NAMED])
    if lines.size > _LINES_NAMED:
        named += ", ..."
    log.warning(
        "%s: %d of %d detections dropped (a value that is not a finite number, or a width or height <= 0) "
        "at line%s %s; the other detections are used",
        path,
        lines.size,
        len(raw),
        "s" if lines.size > 1 else "",
        named,
    )
    kept: NDArray[np.float64] = raw[~bad]
    return kept


def read_results(path: Path) -> NDArray[np.float64]:
    """Read a MOT results file as an (N, 7) array: frame, id, x, y, w, h, score.

    Args:
        path: The file.

    Returns:
        One row per line, in file order.

    Raises:
        SequenceError: The file cannot be read or a line is malformed.
    """
    try:
        return parse_mot_rows(path).values
    except (OSError, ValueError) as err:
        raise SequenceError(f"{path}: cannot read MOT results ({err})") from err


def write_results(path: Path, rows: Sequence[ResultRow]) -> None:
    """Write tracker results in MOT format, sorted by frame then id, whole or not at all.

    Each line is ``frame,id,x,y,w,h,score,-1,-1,-1``.

    Raises:
        OutputError: The file cannot be written.
    """
    ordered = sorted(rows, key=lambda r: (r[0], r[1]))
    write_atomic(
        path,
        (f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.4f},-1,-1,-1\n" for f, i, x, y, w, h, s in ordered),
        what="results",
        hint="check the --out folder",
    )
