"""Score MOT-format tracker results against ground truth with TrackEval.

The metrics themselves (MOTA, IDF1, HOTA, ...) come from the ``trackeval`` package; this module only
stages the files in the folder layout TrackEval expects, runs it silently and collects the numbers.

Typical use::

    report = evaluate(Path("data/gt"), Path("out/results"))
    print(report.to_markdown())

Ground truth (``gt.txt``) rows are ``frame,id,x,y,w,h,conf,class,visibility[,...]``; every row with
``conf != 0`` is scored, whatever its class column. Tracker result rows are
``frame,id,x,y,w,h,score,-1,-1,-1`` in ``<results_dir>/<sequence>.txt``.
"""

from __future__ import annotations

import configparser
import contextlib
import io
import json
import re
import shutil
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import trackeval
from trackeval.utils import TrackEvalException

from agrisort_logs.errors import EvaluationError

__all__ = ["EvalReport", "SequenceScores", "evaluate", "find_gt_sequences"]

_TRACKER_NAME = "agrisort"
_COMBINED_KEY = "COMBINED_SEQ"
_COMBINED_NAME = "COMBINED"
_CLASS = "pedestrian"
_FIELD_SPLIT = re.compile(r"[,\s]+")
# Columns that must be present and numeric: frame, id, x, y, w, h, conf/score.
_MIN_COLUMNS = 7


@dataclass(frozen=True)
class SequenceScores:
    """Scores of one sequence (or of all sequences combined).

    Attributes:
        name: Sequence name (``"COMBINED"`` for the combined scores).
        mota: MOTA as a fraction (1.0 is perfect; can be negative).
        idf1: IDF1 as a fraction in 0..1.
        hota: HOTA as a fraction in 0..1, averaged over TrackEval's localisation thresholds.
        fp: False positives (CLEAR).
        fn: False negatives (CLEAR).
        ids: Identity switches (CLEAR IDSW).
        mt: Mostly tracked ground-truth trajectories.
        ml: Mostly lost ground-truth trajectories.
        gt_ids: Distinct ground-truth ids that were scored.
        track_ids: Distinct tracker ids.
        count_error: ``(track_ids - gt_ids) / gt_ids``, a signed fraction; positive means too many tracks.
    """

    name: str
    mota: float
    idf1: float
    hota: float
    fp: int
    fn: int
    ids: int
    mt: int
    ml: int
    gt_ids: int
    track_ids: int
    count_error: float

    def as_dict(self) -> dict[str, float | int | str]:
        """Return the scores as a flat dict keyed by field name.

        Returns:
            A new dict with one entry per dataclass field, in declaration order.
        """
        return {field.name: getattr(self, field.name) for field in fields(self)}


@dataclass(frozen=True)
class EvalReport:
    """Scores of every evaluated sequence plus the combined scores.

    Attributes:
        sequences: Per-sequence scores, sorted by sequence name.
        combined: TrackEval's combined (COMBINED_SEQ) scores; ``gt_ids`` and ``track_ids`` are summed
            over the sequences and ``count_error`` is computed from those sums.
    """

    sequences: list[SequenceScores]
    combined: SequenceScores

    def to_json(self) -> str:
        """Serialise the report as JSON.

        Returns:
            A JSON object ``{"sequences": [...], "combined": {...}}`` whose entries are
            :meth:`SequenceScores.as_dict` dicts.
        """
        payload = {
            "sequences": [scores.as_dict() for scores in self.sequences],
            "combined": self.combined.as_dict(),
        }
        return json.dumps(payload, indent=2)

    def to_markdown(self) -> str:
        """Render the report as one Markdown table, the combined row last.

        MOTA, IDF1, HOTA and count error are shown as percentages with two decimals.

        Returns:
            The table, ending with a newline.
        """
        header = (
            "| sequence | MOTA | IDF1 | HOTA | FP | FN | IDs | MT | ML | GT ids | track ids | count error |"
        )
        rule = "|" + "---|" * 12
        rows = [header, rule]
        for scores in [*self.sequences, self.combined]:
            rows.append(
                f"| {scores.name} | {100 * scores.mota:.2f}% | {100 * scores.idf1:.2f}% "
                f"| {100 * scores.hota:.2f}% | {scores.fp} | {scores.fn} | {scores.ids} "
                f"| {scores.mt} | {scores.ml} | {scores.gt_ids} | {scores.track_ids} "
                f"| {100 * scores.count_error:+.2f}% |"
            )
        return "\n".join(rows) + "\n"


@dataclass(frozen=True)
class _GtSequence:
    """A ground-truth sequence found on disk."""

    name: str
    folder: Path
    gt_file: Path


@dataclass(frozen=True)
class _MotRow:
    """One parsed line of a MOT text file (only what staging needs)."""

    frame: int
    columns: list[str]
    conf: float


def _gt_file_in(folder: Path) -> Path | None:
    """Return the gt file of a sequence folder, MOTChallenge layout first, or None."""
    for candidate in (folder / "gt" / "gt.txt", folder / "gt.txt"):
        if candidate.is_file():
            return candidate
    return None


def _discover(gt_root: Path) -> list[_GtSequence]:
    """Find the ground-truth sequences under ``gt_root``, sorted by name."""
    if not gt_root.is_dir():
        raise EvaluationError(
            f"ground-truth folder {gt_root} does not exist; pass a sequence folder or a folder of them"
        )
    own = _gt_file_in(gt_root)
    if own is not None:
        return [_GtSequence(gt_root.resolve().name, gt_root, own)]
    found = []
    for child in sorted(gt_root.iterdir()):
        if child.is_dir():
            gt_file = _gt_file_in(child)
            if gt_file is not None:
                found.append(_GtSequence(child.name, child, gt_file))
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
    return {seq.name: seq.gt_file for seq in _discover(gt_root)}


def _parse_mot_file(path: Path, what: str) -> list[_MotRow]:
    """Read and check a MOT text file (comma or whitespace separated).

    Args:
        path: The file.
        what: ``"ground truth"`` or ``"result"``, used in error messages.

    Returns:
        The non-blank rows.

    Raises:
        EvaluationError: The file cannot be read or a row is malformed.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise EvaluationError(
            f"cannot read {what} file {path}: {err}; check that it is a MOT text file"
        ) from err
    rows = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip().rstrip(",")
        if not stripped:
            continue
        parts = _FIELD_SPLIT.split(stripped)
        where = f"{what} file {path} line {line_no}"
        if len(parts) < _MIN_COLUMNS:
            raise EvaluationError(
                f"{where} has {len(parts)} columns; MOT rows need at least frame,id,x,y,w,h,conf"
            )
        try:
            values = [float(part) for part in parts[:_MIN_COLUMNS]]
        except ValueError as err:
            raise EvaluationError(
                f"{where} has a non-numeric value in its first 7 columns; fix the row"
            ) from err
        frame, track_id = values[0], values[1]
        if not frame.is_integer() or frame < 1:
            raise EvaluationError(f"{where} has frame {parts[0]}; frames must be whole numbers starting at 1")
        if not track_id.is_integer() or track_id < 0:
            raise EvaluationError(
                f"{where} has id {parts[1]}; ids must be whole numbers >= 0 (is this a detection file?)"
            )
        rows.append(_MotRow(frame=int(frame), columns=parts, conf=values[6]))
    return rows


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


def _stage_sequence(seq: _GtSequence, result_file: Path | None, gt_dir: Path, tracker_dir: Path) -> None:
    """Write one sequence into the TrackEval layout.

    The staged gt is a normalised copy: the conf column becomes 1 for every row with ``conf != 0`` and
    0 otherwise (TrackEval truncates conf to int, which would drop e.g. conf 0.5), and the class and
    visibility columns become -1 (unused with preprocessing off). The result file is copied as is, or
    staged empty when the sequence has no result file.
    """
    gt_rows = _parse_mot_file(seq.gt_file, "ground truth")
    if not any(row.conf != 0 for row in gt_rows):
        raise EvaluationError(
            f"ground truth {seq.gt_file} has no rows with conf != 0, so there is nothing to score; "
            "annotate it or leave the sequence out"
        )
    result_rows = _parse_mot_file(result_file, "result") if result_file is not None else []
    max_frame = max(row.frame for row in [*gt_rows, *result_rows])

    seq_dir = gt_dir / seq.name
    (seq_dir / "gt").mkdir(parents=True)
    with (seq_dir / "gt" / "gt.txt").open("w", encoding="utf-8") as out:
        for row in gt_rows:
            flag = 1 if row.conf != 0 else 0
            out.write(",".join([str(row.frame), *row.columns[1:6], str(flag), "-1", "-1"]) + "\n")

    real_ini = seq.folder / "seqinfo.ini"
    if real_ini.is_file():
        seq_length = _seq_length_from_ini(real_ini)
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


def _run_trackeval(stage_root: Path, names: list[str], iou_threshold: float) -> dict[str, Any]:
    """Run TrackEval on a staged layout, with all of its output suppressed.

    Returns:
        TrackEval's result dict for the one tracker: ``res[seq or "COMBINED_SEQ"]["pedestrian"][metric]``.
    """
    eval_config = {
        "USE_PARALLEL": False,
        "BREAK_ON_ERROR": True,
        "RETURN_ON_ERROR": False,
        "LOG_ON_ERROR": None,  # the default appends to a log file inside site-packages
        "PRINT_RESULTS": False,
        "PRINT_ONLY_COMBINED": False,
        "PRINT_CONFIG": False,
        "TIME_PROGRESS": False,
        "DISPLAY_LESS_PROGRESS": False,
        "OUTPUT_SUMMARY": False,
        "OUTPUT_EMPTY_CLASSES": False,
        "OUTPUT_DETAILED": False,
        "PLOT_CURVES": False,
    }
    dataset_config = {
        "GT_FOLDER": str(stage_root / "gt"),
        "TRACKERS_FOLDER": str(stage_root / "trackers"),
        "OUTPUT_FOLDER": str(stage_root / "output"),
        "TRACKERS_TO_EVAL": [_TRACKER_NAME],
        "CLASSES_TO_EVAL": [_CLASS],
        "BENCHMARK": "MOT15",
        "SPLIT_TO_EVAL": "train",
        "SKIP_SPLIT_FOL": True,
        "TRACKER_SUB_FOLDER": "data",
        "DO_PREPROC": False,
        "PRINT_CONFIG": False,
        # None: TrackEval reads seqLength from each staged seqinfo.ini (no seqmap file needed).
        "SEQ_INFO": dict.fromkeys(names),
    }
    metric_config = {"THRESHOLD": iou_threshold, "PRINT_CONFIG": False}
    # Evaluator.evaluate prints progress lines unconditionally and tracebacks on errors: swallow both.
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            evaluator = trackeval.Evaluator(eval_config)
            dataset = trackeval.datasets.MotChallenge2DBox(dataset_config)
            metrics = [
                trackeval.metrics.HOTA(dict(metric_config)),
                trackeval.metrics.CLEAR(dict(metric_config)),
                trackeval.metrics.Identity(dict(metric_config)),
            ]
            output_res, output_msg = evaluator.evaluate([dataset], metrics)
    except TrackEvalException as err:
        message = " ".join(str(err).split())
        raise EvaluationError(
            f"TrackEval rejected the staged files: {message}; fix the named input file"
        ) from err
    res = output_res[dataset.get_name()][_TRACKER_NAME]
    if res is None:  # only reachable if BREAK_ON_ERROR were False
        status = output_msg[dataset.get_name()][_TRACKER_NAME]
        raise EvaluationError(f"TrackEval failed: {status}; check the ground-truth and result files")
    return dict(res)


def _count_error(track_ids: int, gt_ids: int) -> float:
    """Signed relative error of the number of tracks; gt_ids is > 0 (checked when staging)."""
    return (track_ids - gt_ids) / gt_ids


def _scores(name: str, per_class: dict[str, Any], gt_ids: int, track_ids: int) -> SequenceScores:
    """Build a SequenceScores from TrackEval's per-class result dict."""
    clear = per_class["CLEAR"]
    return SequenceScores(
        name=name,
        mota=float(clear["MOTA"]),
        idf1=float(per_class["Identity"]["IDF1"]),
        hota=float(np.mean(per_class["HOTA"]["HOTA"])),
        fp=int(clear["CLR_FP"]),
        fn=int(clear["CLR_FN"]),
        ids=int(clear["IDSW"]),
        mt=int(clear["MT"]),
        ml=int(clear["ML"]),
        gt_ids=gt_ids,
        track_ids=track_ids,
        count_error=_count_error(track_ids, gt_ids),
    )


def evaluate(
    gt_root: Path,
    results_dir: Path,
    *,
    sequences: list[str] | None = None,
    iou_threshold: float = 0.5,
) -> EvalReport:
    """Score the tracker results in ``results_dir`` against the ground truth under ``gt_root``.

    Each result file is ``results_dir/<sequence>.txt``. A ground-truth sequence without a result file is
    scored as an empty result (every gt box a false negative). Scoring uses TrackEval's
    MotChallenge2DBox dataset without distractor preprocessing (MOT15 style), so every gt row with
    ``conf != 0`` counts whatever its class, and the HOTA, CLEAR and Identity metrics.

    Args:
        gt_root: A sequence folder or a folder of them (see :func:`find_gt_sequences`).
        results_dir: Folder of MOT result files named after the sequences.
        sequences: Names of the sequences to score; all ground-truth sequences when None. Result files
            of ground-truth sequences left out are ignored.
        iou_threshold: Minimum IoU of a match for CLEAR (MOTA) and Identity (IDF1); HOTA always
            averages over its own thresholds 0.05..0.95.

    Returns:
        Per-sequence and combined scores.

    Raises:
        EvaluationError: A folder is missing, a result file has no ground truth, a requested sequence
            does not exist, a file is malformed, or TrackEval rejects the data.
    """
    if not 0.0 < iou_threshold <= 1.0:
        raise EvaluationError(f"iou_threshold {iou_threshold} is outside (0, 1]; pass a value such as 0.5")
    gt_sequences = {seq.name: seq for seq in _discover(gt_root)}
    if not results_dir.is_dir():
        raise EvaluationError(
            f"results folder {results_dir} does not exist; pass the folder of <sequence>.txt files"
        )
    result_files = {path.stem: path for path in sorted(results_dir.glob("*.txt")) if path.is_file()}
    orphans = sorted(set(result_files) - set(gt_sequences))
    if orphans:
        raise EvaluationError(
            f"result file {result_files[orphans[0]]} has no ground truth under {gt_root}; "
            "add its gt or remove the file"
        )
    if sequences is None:
        names = sorted(gt_sequences)
    else:
        unknown = [name for name in sequences if name not in gt_sequences]
        if unknown:
            raise EvaluationError(
                f"sequence {unknown[0]!r} has no ground truth under {gt_root}; check the name"
            )
        names = sorted(set(sequences))
        if not names:
            raise EvaluationError("the sequences list is empty; name at least one sequence or pass None")

    with tempfile.TemporaryDirectory(prefix="agrisort-eval-") as tmp:
        stage_root = Path(tmp)
        gt_dir = stage_root / "gt"
        tracker_dir = stage_root / "trackers" / _TRACKER_NAME / "data"
        gt_dir.mkdir()
        tracker_dir.mkdir(parents=True)
        for name in names:
            _stage_sequence(gt_sequences[name], result_files.get(name), gt_dir, tracker_dir)
        res = _run_trackeval(stage_root, names, iou_threshold)

    per_sequence = []
    for name in names:
        per_class = res[name][_CLASS]
        counts = per_class["Count"]
        per_sequence.append(_scores(name, per_class, int(counts["GT_IDs"]), int(counts["IDs"])))
    combined = _scores(
        _COMBINED_NAME,
        res[_COMBINED_KEY][_CLASS],
        sum(scores.gt_ids for scores in per_sequence),
        sum(scores.track_ids for scores in per_sequence),
    )
    return EvalReport(sequences=per_sequence, combined=combined)
