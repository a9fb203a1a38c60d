"""Running TrackEval on the staged files and turning its result dict into an :class:`EvalReport`."""

from __future__ import annotations

import contextlib
import io
import logging
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from agrisort_logs.errors import EvaluationError
from agrisort_logs.evaluate.report import EvalReport, SequenceScores
from agrisort_logs.evaluate.staging import discover, stage_sequence

__all__ = ["evaluate"]

log = logging.getLogger(__name__)

_TRACKER_NAME = "agrisort"
_COMBINED_KEY = "COMBINED_SEQ"
_COMBINED_NAME = "COMBINED"
_CLASS = "pedestrian"
TRACKEVAL_REQUIREMENT = "trackeval==1.3.0"  # as scripts/setup.sh installs it


def _run_trackeval(stage_root: Path, names: list[str], iou_threshold: float) -> dict[str, Any]:
    """Run TrackEval on a staged layout, with all of its output suppressed.

    Returns:
        TrackEval's result dict for the one tracker: ``res[seq or "COMBINED_SEQ"]["pedestrian"][metric]``.

    Raises:
        EvaluationError: TrackEval is not installed, or it rejected the staged files.
    """
    try:  # imported here: installed on its own (scripts/setup.sh), without its GUI OpenCV requirement
        import trackeval
        from trackeval.utils import TrackEvalException
    except ImportError as err:
        raise EvaluationError(
            f"TrackEval cannot be imported ({err}); install it without its GUI OpenCV requirement: "
            f"pip install --no-deps {TRACKEVAL_REQUIREMENT}"
        ) from err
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


_NAMES_LISTED = 5
"""How many sequence names an error or warning lists."""


def _listed(names: list[str]) -> str:
    """``a, b, c`` or ``a, b, c, d, e and 3 more``."""
    shown = ", ".join(names[:_NAMES_LISTED])
    return shown if len(names) <= _NAMES_LISTED else f"{shown} and {len(names) - _NAMES_LISTED} more"


def _check_results_found(names: list[str], result_files: dict[str, Path], results_dir: Path) -> None:
    """Raise when no sequence has a result file; warn about the sequences without one."""
    missing = [name for name in names if name not in result_files]
    if not missing:
        return
    if len(missing) == len(names):
        raise EvaluationError(
            f"no results in {results_dir} for {_listed(missing)}: expected <sequence>.txt files such as "
            f"{results_dir / (names[0] + '.txt')}; pass the folder that track wrote (--out)"
        )
    log.warning(
        "%s has no results for %s; scored as empty (every ground-truth box a false negative)",
        results_dir,
        _listed(missing),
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
    scored as an empty result (every gt box a false negative), with a warning naming it; when no
    sequence has one, that is an error (the wrong folder, most likely). Scoring uses TrackEval's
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
        EvaluationError: A folder is missing, a result file has no ground truth, no sequence has a
            result file, a requested sequence does not exist, a file is malformed, or TrackEval rejects
            the data.
    """
    if not 0.0 < iou_threshold <= 1.0:
        raise EvaluationError(f"iou_threshold {iou_threshold} is outside (0, 1]; pass a value such as 0.5")
    gt_sequences = {seq.name: seq for seq in discover(gt_root)}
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
            stage_sequence(gt_sequences[name], result_files.get(name), gt_dir, tracker_dir)
        _check_results_found(names, result_files, results_dir)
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
