"""A CVAT "MOT 1.1" export to MOT ground truth that ``agrisort-logs eval`` scores against.

CVAT exports MOT 1.1 (through Datumaro's ``mot_seq_gt`` format) as a zip, or once unpacked a folder::

    gt/gt.txt       frame_id,track_id,x,y,w,h,not_ignored,class_id,visibility  (frames from 1; no header)
    gt/labels.txt   the label names, one a line; class_id k is line k (optional: MOT's own classes)
    img1/000001.jpg the frames, when exported with images

A box drawn as a shape rather than as part of a track has track_id -1: it has no identity to score a
tracker with and is left out (counted). Rows whose ``not_ignored`` flag is 0 stay, and ``eval`` ignores
them. The sequence written is ``OUT/gt/gt.txt`` and ``OUT/gt/labels.txt``, with ``OUT/img1`` and
``OUT/seqinfo.ini`` when the export has frames; ``eval --gt OUT`` scores results named ``<OUT's name>.txt``.
"""

from __future__ import annotations

import os
import shutil
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from agrisort_logs.files import temp_folder_beside
from agrisort_logs.mot import MAX_FRAME, MAX_TRACK_ID
from converters.errors import CvatExportError
from converters.images import IMAGE_SUFFIXES

__all__ = ["CvatGroundTruth", "cvat_to_mot", "is_cvat_export"]

_GT = "gt/gt.txt"
_LABELS = "gt/labels.txt"
_MOT_LABELS = (  # Datumaro's MotLabel: the classes of a MOT export without labels.txt
    "pedestrian",
    "person on vehicle",
    "car",
    "bicycle",
    "motorbike",
    "non motorized vehicle",
    "static person",
    "distractor",
    "occluder",
    "occluder on the ground",
    "occluder full",
    "reflection",
)
_OUR_FILES = {"gt", "img1", "seqinfo.ini"}


@dataclass(frozen=True)
class CvatGroundTruth:
    """What a CVAT export became.

    Attributes:
        sequence: The ground-truth sequence folder.
        rows: Boxes written to gt/gt.txt.
        tracks: Distinct track ids among them.
        frames: The last frame with a box (or the number of frames exported, when larger).
        labels: The label names, class_id 1 first.
        untracked: Boxes left out for having no track (track_id -1).
        other_labels: Boxes left out for another label than the one asked for.
        images: Frames copied to img1/ (0 when the export has none).
    """

    sequence: Path
    rows: int
    tracks: int
    frames: int
    labels: list[str]
    untracked: int
    other_labels: int
    images: int


class _Export:
    """The files of an export, from a zip or a folder, by their path inside it (``gt/gt.txt``...)."""

    def __init__(self, src: Path) -> None:
        self.src = src
        self._zip: zipfile.ZipFile | None = None
        names: list[str]
        try:
            if src.is_dir():
                names = [p.relative_to(src).as_posix() for p in src.rglob("*") if p.is_file()]
            else:
                self._zip = zipfile.ZipFile(src)
                names = [n for n in self._zip.namelist() if not n.endswith("/")]
        except (OSError, zipfile.BadZipFile) as err:
            raise CvatExportError(f"{src}: cannot read the export ({err}); give CVAT's MOT 1.1 zip") from err
        gts = sorted((n for n in names if n == _GT or n.endswith("/" + _GT)), key=len)
        if not gts:
            raise CvatExportError(
                f"{src}: no gt/gt.txt inside; export the task from CVAT as 'MOT 1.1' and give that zip"
            )
        self.root = gts[0][: -len(_GT)]  # "" or "taskname/"
        self.names = {n[len(self.root) :] for n in names if n.startswith(self.root)}

    def text(self, name: str) -> str | None:
        if name not in self.names:
            return None
        try:
            raw = (
                self._zip.read(self.root + name) if self._zip else (self.src / self.root / name).read_bytes()
            )
            return raw.decode("utf-8-sig")
        except (OSError, KeyError, UnicodeDecodeError, zipfile.BadZipFile) as err:
            raise CvatExportError(f"{self.src}: cannot read {name} ({err})") from err

    def images(self) -> list[str]:
        found = [
            n
            for n in self.names
            if n.startswith("img1/") and PurePosixPath(n).suffix.lower() in IMAGE_SUFFIXES
        ]
        return sorted(found)

    def copy(self, name: str, dst: Path) -> None:
        try:
            if self._zip is not None:
                with self._zip.open(self.root + name) as fin, dst.open("wb") as fout:
                    shutil.copyfileobj(fin, fout)
            else:
                shutil.copyfile(self.src / self.root / name, dst)
        except (OSError, KeyError, zipfile.BadZipFile) as err:
            raise CvatExportError(f"{self.src}: cannot copy {name} ({err})") from err

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()


def is_cvat_export(path: Path) -> bool:
    """Whether ``path`` looks like a CVAT MOT export: a zip, or a folder with gt/gt.txt and no seqinfo.ini."""
    if path.is_dir():
        return (path / _GT).is_file() and not (path / "seqinfo.ini").is_file()
    return path.suffix.lower() == ".zip" and path.is_file()


def _rows(src: Path, text: str) -> Iterator[tuple[int, list[float]]]:
    """(line number, the nine values) of each row of gt.txt."""
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        fields = [f.strip() for f in line.split(",")]
        try:
            values = [float(f) for f in fields[:9]]
        except ValueError:
            values = []
        if (
            len(values) < 6
            or not np.isfinite(values).all()
            or not 1 <= values[0] <= MAX_FRAME
            or values[0] != int(values[0])
            or abs(values[1]) > MAX_TRACK_ID
        ):
            raise CvatExportError(
                f"{src}: gt/gt.txt line {n} is not frame,track,x,y,w,h,not_ignored,class,visibility "
                f"({line.strip()[:60]!r}); export again as MOT 1.1"
            )
        values += [1.0, -1.0, 1.0][len(values) - 6 :]
        yield n, values


@contextmanager
def _sequence_folder(out: Path) -> Iterator[Path]:
    """A temporary folder that replaces ``out`` (an earlier ground truth, or nothing) when the block ends."""
    if out.exists() and (not out.is_dir() or any(p.name not in _OUR_FILES for p in out.iterdir())):
        raise CvatExportError(
            f"{out}: exists and holds other files; choose a new folder for the ground truth"
        )
    tmp = temp_folder_beside(out)
    try:
        yield tmp
        old = tmp.with_name(tmp.name + ".old")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def cvat_to_mot(export: Path, out: Path, *, label: str | None = None, fps: float = 30.0) -> CvatGroundTruth:
    """Turn a CVAT "MOT 1.1" export into a MOT ground-truth sequence folder.

    Args:
        export: The export: CVAT's zip, or the folder it unpacks to (gt/gt.txt, gt/labels.txt, img1/).
        out: The sequence folder to write; its name is the sequence's (results must be ``<name>.txt``).
            An earlier ground truth there is replaced; a folder holding anything else is refused.
        label: Keep only the boxes of this label (default: all).
        fps: The frame rate written to seqinfo.ini when the export has frames (CVAT does not keep it).

    Returns:
        What was written.

    Raises:
        CvatExportError: No gt/gt.txt, a malformed row, an unknown label, no tracked box, or ``out`` is taken.
        OutputError: The folder cannot be written.
    """
    export, out = Path(export), Path(out)
    if not export.exists():
        raise CvatExportError(f"{export}: no such file or folder; give CVAT's MOT 1.1 zip")
    ex = _Export(export)
    try:
        gt_text = ex.text(_GT) or ""
        labels_text = ex.text(_LABELS)
        labels = (
            [s.strip() for s in labels_text.splitlines()] if labels_text is not None else list(_MOT_LABELS)
        )
        wanted: int | None = None
        if label is not None:
            if label not in labels:
                raise CvatExportError(f"{export}: no label {label!r}; the export has {', '.join(labels)}")
            wanted = labels.index(label) + 1
        lines: list[str] = []
        untracked = other = 0
        ids: set[int] = set()
        last = 0
        for _, v in _rows(export, gt_text):
            frame, tid, x, y, w, h, keep, cls, vis = v[:9]
            if wanted is not None and int(cls) != wanted:
                other += 1
                continue
            if tid <= 0:
                untracked += 1
                continue
            ids.add(int(tid))
            last = max(last, int(frame))
            lines.append(
                f"{int(frame)},{int(tid)},{x:g},{y:g},{w:g},{h:g},{int(keep != 0)},{int(cls)},{vis:g}\n"
            )
        if not lines:
            why = f" ({untracked} boxes without a track: draw them as tracks in CVAT)" if untracked else ""
            raise CvatExportError(f"{export}: no tracked box{' of label ' + label if label else ''}{why}")
        images = ex.images()
        with _sequence_folder(out) as tmp:
            (tmp / "gt").mkdir()
            (tmp / "gt" / "gt.txt").write_text("".join(lines), encoding="utf-8")
            (tmp / "gt" / "labels.txt").write_text("\n".join(labels) + "\n", encoding="utf-8")
            if images:
                _copy_images(ex, images, tmp, fps, out.name)
    finally:
        ex.close()
    return CvatGroundTruth(
        out, len(lines), len(ids), max(last, len(images)), labels, untracked, other, len(images)
    )


def _copy_images(ex: _Export, images: list[str], seq: Path, fps: float, name: str) -> None:
    """Copy the frames to ``seq/img1`` and describe them in seqinfo.ini."""
    (seq / "img1").mkdir()
    for image in images:
        ex.copy(image, seq / "img1" / PurePosixPath(image).name)
    first = seq / "img1" / PurePosixPath(images[0]).name
    img = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CvatExportError(f"{ex.src}: cannot decode {images[0]}")
    (seq / "seqinfo.ini").write_text(
        f"[Sequence]\nname={name}\nimDir=img1\nframeRate={fps:g}\nseqLength={len(images)}\n"
        f"imWidth={img.shape[1]}\nimHeight={img.shape[0]}\nimExt={first.suffix}\n",
        encoding="utf-8",
    )
