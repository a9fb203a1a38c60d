"""Why a sequence's count is what it is: each ground-truth bunch against the track ids that covered it.

Every frame's ground-truth boxes and result boxes are matched one to one (the Hungarian algorithm on
IoU, at least 0.5, as CLEAR MOT does). A track id belongs to the bunch it matched in most of its
frames; a track id that never matched is a false track. Then, per sequence:

- splits: extra ids of a bunch (a bunch covered by three ids is two splits);
- merges: ids that matched more than one bunch, each in at least ``MERGE_MIN_FRAMES`` frames;
- missed: bunches that no track id belongs to (never counted);
- and the identity ``track ids - GT bunches == splits + false - missed``.

Where the sequence has the detections it was tracked on (det/det.txt), two more columns say what the
detector left to count: bunches that no detection matched in any frame (never detected: no tracker
can count them, so a sequence's count error cannot be above ``-never detected`` from them alone) and
bunches matched by one detection only (detected once: counting them means confirming a track on one
detection, which clutter also gives).

    python benchmarks/breakdown.py GT_FOLDER RESULTS_FOLDER   # one MOT results file per sequence
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agrisort_logs.mot import find_sequences, parse_mot_rows, read_sequence_info  # noqa: E402

MERGE_MIN_FRAMES = 3
MIN_IOU = 0.5


@dataclass
class Breakdown:
    """One sequence's count, explained."""

    name: str
    gt_bunches: int = 0
    track_ids: int = 0
    splits: int = 0
    merges: int = 0
    false_tracks: int = 0
    missed: int = 0
    missed_ids: list[int] = field(default_factory=list)
    never_detected: int | None = None
    detected_once: int | None = None

    @property
    def count_error(self) -> int:
        return self.track_ids - self.gt_bunches


def _boxes(rows: np.ndarray) -> np.ndarray:
    return np.column_stack([rows[:, 2], rows[:, 3], rows[:, 2] + rows[:, 4], rows[:, 3] + rows[:, 5]])


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def read_rows(path: Path, gt: bool) -> np.ndarray:
    """MOT rows as an (N, 6) array [frame, id, x, y, w, h]; ground truth keeps only its considered rows."""
    values = parse_mot_rows(path).values
    if gt:
        values = values[values[:, 6] != 0]
    return values[:, :6]


def matched_pairs(gt: np.ndarray, result: np.ndarray) -> Counter[tuple[int, int]]:
    """(result id, gt id) -> frames where they were matched one to one (Hungarian, IoU >= ``MIN_IOU``)."""
    pairs: Counter[tuple[int, int]] = Counter()
    for f in np.unique(np.concatenate([gt[:, 0], result[:, 0]])):
        g, r = gt[gt[:, 0] == f], result[result[:, 0] == f]
        if not len(g) or not len(r):
            continue
        iou = _iou(_boxes(r), _boxes(g))
        ri, gi = linear_sum_assignment(-iou)
        for a, b in zip(ri, gi, strict=True):
            if iou[a, b] >= MIN_IOU:
                pairs[int(r[a, 1]), int(g[b, 1])] += 1
    return pairs


def detection_counts(gt: np.ndarray, detections: np.ndarray) -> Counter[int]:
    """gt id -> frames in which a detection matched it (detections are rows like results; ids unused)."""
    rows = detections.copy()
    rows[:, 1] = np.arange(len(rows))  # every detection its own id, so that each matches on its own
    out: Counter[int] = Counter()
    for (_, g_id), n in matched_pairs(gt, rows).items():
        out[g_id] += n
    return out


def breakdown(
    name: str, gt: np.ndarray, result: np.ndarray, detections: np.ndarray | None = None
) -> Breakdown:
    """Match ``gt`` and ``result`` rows frame by frame and explain the count; with the ``detections``
    the sequence was tracked on, also what the detector left to count."""
    pairs = matched_pairs(gt, result)
    by_track: dict[int, Counter[int]] = defaultdict(Counter)
    for (t, g_id), n in pairs.items():
        by_track[t][g_id] = n
    out = Breakdown(name, gt_bunches=len(np.unique(gt[:, 1])), track_ids=len(np.unique(result[:, 1])))
    owner: Counter[int] = Counter()
    for t in np.unique(result[:, 1]).astype(int):
        matched = by_track.get(int(t))
        if not matched:
            out.false_tracks += 1
            continue
        owner[matched.most_common(1)[0][0]] += 1
        if sum(1 for n in matched.values() if n >= MERGE_MIN_FRAMES) > 1:
            out.merges += 1
    out.splits = sum(n - 1 for n in owner.values())
    out.missed_ids = sorted(int(g_id) for g_id in np.unique(gt[:, 1]) if int(g_id) not in owner)
    out.missed = len(out.missed_ids)
    if detections is not None:
        seen = detection_counts(gt, detections)
        ids = [int(g_id) for g_id in np.unique(gt[:, 1])]
        out.never_detected = sum(1 for g_id in ids if not seen.get(g_id))
        out.detected_once = sum(1 for g_id in ids if seen.get(g_id) == 1)
    return out


def sequence_breakdown(sequence: Path, results: Path) -> Breakdown:
    """The breakdown of one rendered sequence against its results file ``results`` (and its det/det.txt,
    where there is one)."""
    det = sequence / "det" / "det.txt"
    return breakdown(
        sequence.name,
        read_rows(sequence / "gt" / "gt.txt", gt=True),
        read_rows(results, gt=False),
        read_rows(det, gt=False) if det.is_file() else None,
    )


def print_table(items: list[Breakdown], extra: dict[str, dict[str, str]] | None = None) -> None:
    """Print the breakdowns as a markdown table; ``extra``: more columns, by heading, of cells by sequence.

    The detector's columns (never detected, detected once) are there when every item has them."""
    extra = dict(extra or {})
    if items and all(b.never_detected is not None for b in items):
        extra = {
            "never detected": {b.name: str(b.never_detected) for b in items}
            | {"all": str(sum(b.never_detected or 0 for b in items))},
            "detected once": {b.name: str(b.detected_once) for b in items}
            | {"all": str(sum(b.detected_once or 0 for b in items))},
        } | extra
    print(
        "| sequence | GT bunches | final ids | count error | splits | merges | false tracks | missed |"
        + "".join(f" {h} |" for h in extra)
    )
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(extra))
    for b in items:
        pct = 100 * b.count_error / max(b.gt_bunches, 1)
        print(
            f"| {b.name} | {b.gt_bunches} | {b.track_ids} | {b.count_error:+d} ({pct:+.1f}%) | {b.splits} | "
            f"{b.merges} | {b.false_tracks} | {b.missed} |"
            + "".join(f" {c.get(b.name, '')} |" for c in extra.values())
        )
    gt = sum(b.gt_bunches for b in items)
    abs_err = sum(abs(b.count_error) for b in items)
    total = sum(b.track_ids for b in items)
    print(
        f"| all | {gt} | {total} | {abs_err} summed abs ({100 * abs_err / max(gt, 1):.1f}%) "
        f"| {sum(b.splits for b in items)} | {sum(b.merges for b in items)} | "
        f"{sum(b.false_tracks for b in items)} | {sum(b.missed for b in items)} |"
        + "".join(f" {c.get('all', '')} |" for c in extra.values())
    )


def variety(photos: list[str]) -> str:
    """A sequence's vine variety from its photographs' names (CFR_..., CSV_...), or "mixed"."""
    kinds = {p.split("_", 1)[0] for p in photos}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def print_by_variety(runs: dict[str, list[Breakdown]], varieties: dict[str, str]) -> None:
    """One line per run and vine variety: the summed absolute count error and what it is made of.

    ``runs``: breakdowns by run name; ``varieties``: sequence name -> variety (:func:`variety`)."""
    print(
        "| run | variety | sequences | GT bunches | summed abs count error | splits | false tracks | missed "
        "| never detected | detected once |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run, items in runs.items():
        for kind in sorted({varieties.get(b.name, "mixed") for b in items}):
            sel = [b for b in items if varieties.get(b.name, "mixed") == kind]
            gt = sum(b.gt_bunches for b in sel)
            err = sum(abs(b.count_error) for b in sel)
            print(
                f"| {run} | {kind} | {len(sel)} | {gt} | {err} ({100 * err / max(gt, 1):.1f}%) | "
                f"{sum(b.splits for b in sel)} | {sum(b.false_tracks for b in sel)} | "
                f"{sum(b.missed for b in sel)} | {sum(b.never_detected or 0 for b in sel)} | "
                f"{sum(b.detected_once or 0 for b in sel)} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("gt", type=Path, help="a folder of rendered MOT sequences")
    ap.add_argument("results", type=Path, help="a folder with one results file per sequence, SEQ.txt")
    args = ap.parse_args()
    items = []
    for seq in find_sequences([args.gt]):
        name = read_sequence_info(seq).name
        items.append(sequence_breakdown(seq, args.results / f"{name}.txt"))
    print_table(items)


if __name__ == "__main__":
    main()
