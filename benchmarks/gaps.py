"""Detection-gap benchmark: does a short outage of the detector split tracks?

    python benchmarks/gaps.py [--cache DIR] [--shared DIR] [--no-peers] [--seconds 0.5 2]

A detector restart or a burst of dropped messages leaves frames without detections while the
camera keeps moving and its frames keep arriving. This runs the trackers of
``benchmarks/tracking.py`` on vinesim's bench.json (rendered into the cache once, like there)
intact and with the detections removed during three gaps per sequence, centred at 0.25, 0.5
and 0.75 of its length, each ``seconds`` long (frames = round(seconds * the sequence's fps));
the frames themselves are still given. Everything is scored against the full ground truth,
and markdown tables print the count (tracker ids against GT ids) and HOTA / IDF1 of each
condition beside the intact run's, on COMBINED and per sequence.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agrisort_logs.evaluate import EvalReport, evaluate  # noqa: E402
from agrisort_logs.mot import (  # noqa: E402
    FrameDetections,
    SequenceInfo,
    find_sequences,
    parse_mot_rows,
    read_detections,
    read_sequence_info,
    write_results,
)
from benchmarks.tracking import DEFAULT_CACHE, Runner, load_frames, ours, peer, render, slug  # noqa: E402

FRACTIONS = (0.25, 0.5, 0.75)
INTACT = "intact"


def gap_frames(length: int, fps: float, seconds: float, fractions: tuple[float, ...] = FRACTIONS) -> set[int]:
    """The 1-based frames of the gaps: ``round(seconds * fps)`` frames centred at each fraction.

    Args:
        length: Frames in the sequence.
        fps: Its frame rate.
        seconds: Length of each gap.
        fractions: Where the gaps are centred, as fractions of the length.

    Returns:
        The frames whose detections are removed (gaps are clipped to the sequence).
    """
    n = max(1, round(seconds * fps))
    out: set[int] = set()
    for f in fractions:
        start = round(f * length) - n // 2 + 1
        out.update(k for k in range(start, start + n) if 1 <= k <= length)
    return out


def without(dets: dict[int, FrameDetections], frames: set[int]) -> dict[int, FrameDetections]:
    """The detections with those of ``frames`` removed."""
    return {k: d for k, d in dets.items() if k not in frames}


def hidden_ids(info: SequenceInfo, frames: set[int]) -> int:
    """Ground-truth ids seen only in ``frames``: no tracker counts them once those frames lose detections."""
    gt = parse_mot_rows(info.path / "gt" / "gt.txt", "comma-or-space").values
    gt = gt[gt[:, 6] != 0]
    seen_outside = {int(i) for f, i in gt[:, :2] if int(f) not in frames}
    return len({int(i) for i in gt[:, 1]} - seen_outside)


def condition(seconds: float) -> str:
    """A gap length's name in tables and result folders."""
    return f"gaps {seconds:g}s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--cache", type=Path, default=DEFAULT_CACHE, help=f"rendered sequences (default {DEFAULT_CACHE})"
    )
    ap.add_argument(
        "--shared", type=Path, default=REPO.parent / "shared", help="the shared folder with vinesim/"
    )
    ap.add_argument("--no-peers", action="store_true", help="run only AgriSORT")
    ap.add_argument(
        "--seconds", type=float, nargs="+", default=[0.5, 2.0], help="gap lengths (default 0.5 2)"
    )
    args = ap.parse_args()

    render(args.shared, args.cache)
    infos = [read_sequence_info(s) for s in find_sequences([args.cache])]
    runners: dict[str, Runner] = {"AgriSORT default": ours("default"), "AgriSORT paper": ours("paper")}
    if not args.no_peers:
        from benchmarks.peers import available_peers

        for name in available_peers():
            runners[name] = peer(name)
    conditions = [INTACT] + [condition(s) for s in args.seconds]
    results = args.cache.with_name(args.cache.name + "-gaps-results")
    removed = {c: [0, 0, 0] for c in conditions}  # frames, detections, GT ids seen only in the gaps
    for info in infos:
        frames = load_frames(info)
        dets = read_detections(info.path / "det" / "det.txt", info.length)
        variants = {INTACT: dets}
        for s in args.seconds:
            gone = gap_frames(info.length, info.frame_rate, s)
            variants[condition(s)] = without(dets, gone)
            removed[condition(s)][0] += len(gone)
            removed[condition(s)][1] += sum(len(dets[k].scores) for k in gone if k in dets)
            removed[condition(s)][2] += hidden_ids(info, gone)
        for name, run in runners.items():
            for cond, d in variants.items():
                rows, _ = run(info, frames, d)
                write_results(results / slug(name) / slug(cond) / f"{info.name}.txt", rows)
            print(f"  {info.name}: {name}", file=sys.stderr, flush=True)
        del frames

    reports: dict[tuple[str, str], EvalReport] = {
        (name, cond): evaluate(args.cache, results / slug(name) / slug(cond))
        for name in runners
        for cond in conditions
    }
    gaps = ", ".join(
        f"{condition(s)}: {removed[condition(s)][0]} frames, {removed[condition(s)][1]} detections"
        for s in args.seconds
    )
    print(
        f"\nDetection gaps on vinesim bench.json ({sum(i.length for i in infos)} frames; 3 gaps per "
        f"sequence centred at {'/'.join(f'{f:g}' for f in FRACTIONS)} of its length, detections "
        f"removed, frames kept; {gaps}). COMBINED; extra ids = tracks - intact run's tracks; GT only in "
        "gaps = GT ids seen only in the gap frames (no tracker can count them)\n"
    )
    head = ["tracker", "detections", "HOTA", "IDF1", "IDs", "tracks / GT", "count error", "extra ids"]
    print("| " + " | ".join([*head, "GT only in gaps"]) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in runners:
        base = reports[(name, INTACT)].combined
        for cond in conditions:
            c = reports[(name, cond)].combined
            print(
                f"| {name} | {cond} | {c.hota * 100:.2f} | {c.idf1 * 100:.2f} | {c.ids} | "
                f"{c.track_ids} / {c.gt_ids} | {c.count_error * 100:+.1f}% | "
                f"{c.track_ids - base.track_ids:+d} | {removed[cond][2]} |"
            )
    names = [i.name for i in infos]
    print("\nPer sequence (tracks / GT, HOTA / IDF1)\n")
    print("| tracker | detections | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for name in runners:
        for cond in conditions:
            by = {s.name: s for s in reports[(name, cond)].sequences}
            cells = [
                f"{by[n].track_ids} / {by[n].gt_ids}, {by[n].hota * 100:.1f} / {by[n].idf1 * 100:.1f}"
                for n in names
            ]
            print(f"| {name} | {cond} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
