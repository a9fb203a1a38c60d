"""Finding ground-truth sequences, reading and checking MOT files, staging them in TrackEval's layout."""

from __future__ import annotations

import configparser
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agrisort_logs.errors import EvaluationError
from agrisort_logs.mot import MAX_FRAME, MAX_TRACK_ID, MotFormatError, MotRows, parse_mot_rows

__all__ = ["GtSequence", "discover", "find_gt_sequences", "read_mot_file", "stage_sequence"]


@dataclass(frozen=True)
class GtSequence:
    """A ground-truth sequence found on disk.

    Attributes:
        name: Sequence name (its folder's name).
        folder: The sequence folder (may hold a seqinfo.ini).
        gt_file: Its ``gt/gt.txt`` or ``gt.txt``.
    """

    name: str
    folder: Path
    gt_file: Path


def _gt_file_in(folder: Path) -> Path | None:
    """Return the gt file of a sequence folder, MOTChallenge layout first, or None."""
    for candidate in (folder / "gt" / "gt.txt", folder / "gt.txt"):
        if candidate.is_file():
            return candidate
    return None


def discover(gt_root: Path) -> list[GtSequence]:
    """Find the ground-truth sequences under ``gt_root`` (see :func:`find_gt_sequences`).

    Args:
        gt_root: A sequence folder, or a folder whose subfolders are sequence folders.

    Returns:
        The sequences, sorted by name.

    Raises:
        EvaluationError: ``gt_root`` is not a folder or holds no ground truth.
    """
    if not gt_root.is_dir():
        raise EvaluationError(
            f"ground-truth folder {gt_root} does not exist; pass a sequence folder or a folder of them"
        )
    own = _gt_file_in(gt_root)
    if own is not None:
        return [GtSequence(gt_root.resolve().name, gt_root, own)]
    found = []
    for child in sorted(gt_root.iterdir()):
        if child.is_dir():
            gt_file = _gt_file_in(child)
            if gt_file is not None:
                found.append(GtSequence(child.name, child, gt_file))
    if not found:
        raise EvaluationError(
            f"no gt/gt.txt or gt.txt found in {gt_root} or its subfolders; point at MOT ground truth"
        )
    return found


def find_gt_sequences(gt_root: Path) -> dict[str, Path]:
    """Map sequence name -> its gt.txt.

    ``gt_root`` may be a single sequence folder or a folder of them; a sequence folder holds
    ``gt/gt.txt`` (MOTChallenge layout) or ``gt.txt`` directly (py-motmetrics layout). When a folder has
    both, ``gt/gt.txt`` wins. Subfolders without ground truth (e.g. ``seqmaps``) are ignored.

    Args:
        gt_root: A sequence folder, or a folder whose subfolders are sequence folders.

    Returns:
        Sequence name (the folder name) -> path of its ground-truth file, sorted by name.

    Raises:
        EvaluationError: ``gt_root`` is not a folder or holds no ground truth.
    """
    return {seq.name: seq.gt_file for seq in discover(gt_root)}


def read_mot_file(path: Path, what: str) -> MotRows:
    """Read and check a MOT text file (comma or whitespace separated).

    The first bad line in the file is reported: too few columns, a non-numeric value in the first seven,
    a frame that is not a whole number >= 1, an id that is not a whole number >= 0, or an x, y, w, h or
    conf that is not a finite number (nan, inf).

    Args:
        path: The file.
        what: ``"ground truth"`` or ``"result"``, used in error messages.

    Returns:
        The non-blank rows.

    Raises:
        EvaluationError: The file cannot be read or a row is malformed.
    """
    try:
        rows = parse_mot_rows(path, "comma-or-space")
    except MotFormatError as err:
        _check_frames_and_ids(err.before, path, what)  # a bad frame or id on an earlier line comes first
        where = f"{what} file {path} line {err.line}"
        if err.columns is not None:
            raise EvaluationError(
                f"{where} has {err.columns} columns; MOT rows need at least frame,id,x,y,w,h,conf"
            ) from err
        raise EvaluationError(f"{where} has a non-numeric value in its first 7 columns; fix the row") from err
    except (OSError, UnicodeDecodeError) as err:
        raise EvaluationError(
            f"cannot read {what} file {path}: {err}; check that it is a MOT text file"
        ) from err
    _check_frames_and_ids(rows, path, what)
    return rows


def _whole(values: NDArray[np.float64], least: int, most: int) -> NDArray[np.bool_]:
    """Which values are finite whole numbers from ``least`` to ``most``."""
    ok: NDArray[np.bool_] = np.isfinite(values) & (np.floor(values) == values) & (values >= least)
    return ok & (values <= most)


_VALUE_COLUMNS = ("x", "y", "w", "h", "conf")
"""Columns 3 to 7 of a MOT row, which must be finite numbers."""


def _check_frames_and_ids(rows: MotRows, path: Path, what: str) -> None:
    """Raise for the first row with a bad frame, id, or box or conf value.

    A frame must be a whole number from 1 to :data:`~agrisort_logs.mot.MAX_FRAME`, an id one from 0 to
    :data:`~agrisort_logs.mot.MAX_TRACK_ID`, and x, y, w, h and conf finite numbers.
    """
    frame_ok = _whole(rows.values[:, 0], 1, MAX_FRAME)
    id_ok = _whole(rows.values[:, 1], 0, MAX_TRACK_ID)
    finite = np.isfinite(rows.values[:, 2 : 2 + len(_VALUE_COLUMNS)])
    bad = np.flatnonzero(~(frame_ok & id_ok & finite.all(axis=1)))
    if bad.size == 0:
        return
    row = int(bad[0])
    fields = rows.fields(row)
    where = f"{what} file {path} line {rows.line_numbers[row]}"
    if not frame_ok[row]:
        raise EvaluationError(
            f"{where} has frame {fields[0]}; frames must be whole numbers from 1 to {MAX_FRAME}"
        )
    if not id_ok[row]:
        raise EvaluationError(
            f"{where} has id {fields[1]}; ids must be whole numbers from 0 to {MAX_TRACK_ID} "
            "(is this a detection file?)"
        )
    column = int(np.flatnonzero(~finite[row])[0])
    raise EvaluationError(
        f"{where} has {_VALUE_COLUMNS[column]} {fields[2 + column]}, not a finite number; fix the row"
    )


def _seq_length_from_ini(ini_file: Path) -> int:
    """Read ``[Sequence] seqLength`` from a seqinfo.ini."""
    parser = configparser.ConfigParser()
    try:
        parser.read(ini_file, encoding="utf-8")
        return int(parser["Sequence"]["seqLength"])
    except (configparser.Error, KeyError, ValueError, UnicodeDecodeError) as err:
        raise EvaluationError(
            f"{ini_file} has no valid [Sequence] seqLength; fix it or delete it to let it be derived"
        ) from err


def stage_sequence(seq: GtSequence, result_file: Path | None, gt_dir: Path, tracker_dir: Path) -> None:
    """Write one sequence into the TrackEval layout.

    The staged gt is a normalised copy: the conf column becomes 1 for every row with ``conf != 0`` and
    0 otherwise (TrackEval truncates conf to int, which would drop e.g. conf 0.5), and the class and
    visibility columns become -1 (unused with preprocessing off). The result file is copied as is, or
    staged empty when the sequence has no result file.

    Args:
        seq: The ground-truth sequence.
        result_file: Its tracker results, or None when there are none.
        gt_dir: TrackEval's gt folder; ``<gt_dir>/<name>/`` is created.
        tracker_dir: The tracker's data folder; ``<name>.txt`` is written there.

    Raises:
        EvaluationError: A file is malformed, the gt has nothing to score, or seqinfo.ini's seqLength
            is invalid or shorter than the frames used.
    """
    gt_rows = read_mot_file(seq.gt_file, "ground truth")
    scored = gt_rows.values[:, 6] != 0
    if not np.any(scored):
        raise EvaluationError(
            f"ground truth {seq.gt_file} has no rows with conf != 0, so there is nothing to score; "
            "annotate it or leave the sequence out"
        )
    max_frame = int(gt_rows.values[:, 0].max())
    if result_file is not None:
        result_rows = read_mot_file(result_file, "result")
        if len(result_rows.values):
            max_frame = max(max_frame, int(result_rows.values[:, 0].max()))

    seq_dir = gt_dir / seq.name
    (seq_dir / "gt").mkdir(parents=True)
    with (seq_dir / "gt" / "gt.txt").open("w", encoding="utf-8") as out:
        for row, (frame, flag) in enumerate(zip(gt_rows.values[:, 0], scored, strict=True)):
            columns = gt_rows.fields(row)
            out.write(",".join([str(int(frame)), *columns[1:6], str(int(flag)), "-1", "-1"]) + "\n")

    real_ini = seq.folder / "seqinfo.ini"
    if real_ini.is_file():
        seq_length = _seq_length_from_ini(real_ini)
        if not 1 <= seq_length <= MAX_FRAME:
            raise EvaluationError(
                f"{real_ini} says seqLength={seq_length}; give the number of frames (1 to {MAX_FRAME})"
            )
        if seq_length < max_frame:
            raise EvaluationError(
                f"{real_ini} says seqLength={seq_length} but gt/results reach frame {max_frame}; "
                "fix seqLength or the frame numbers"
            )
        shutil.copyfile(real_ini, seq_dir / "seqinfo.ini")
    else:
        (seq_dir / "seqinfo.ini").write_text(
            f"[Sequence]\nname={seq.name}\nseqLength={max_frame}\n", encoding="utf-8"
        )

    staged_result = tracker_dir / f"{seq.name}.txt"
    if result_file is None:
        staged_result.write_text("", encoding="utf-8")
    else:
        shutil.copyfile(result_file, staged_result)
