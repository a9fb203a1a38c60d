"""Score MOT-format tracker results against ground truth with TrackEval.

The metrics themselves (MOTA, IDF1, HOTA, ...) come from the ``trackeval`` package; this package only
stages the files in the folder layout TrackEval expects (:mod:`.staging`), runs it silently and collects
the numbers (:mod:`.scoring`) into a report (:mod:`.report`).

Typical use::

    report = evaluate(Path("data/gt"), Path("out/results"))
    print(report.to_markdown())

Ground truth (``gt.txt``) rows are ``frame,id,x,y,w,h,conf,class,visibility[,...]``; every row with
``conf != 0`` is scored, whatever its class column. Tracker result rows are
``frame,id,x,y,w,h,score,-1,-1,-1`` in ``<results_dir>/<sequence>.txt``.
"""

from agrisort_logs.evaluate.report import EvalReport, SequenceScores
from agrisort_logs.evaluate.scoring import evaluate
from agrisort_logs.evaluate.staging import find_gt_sequences

__all__ = ["EvalReport", "SequenceScores", "evaluate", "find_gt_sequences"]
