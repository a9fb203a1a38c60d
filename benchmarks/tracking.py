"""Tracking benchmark on vinesim's bench.json: AgriSORT presets against peer trackers.

    python benchmarks/tracking.py [--cache DIR] [--shared DIR] [--no-peers]

Renders ../shared/vinesim/bench.json into a cache folder outside the repository (once),
decodes each sequence's frames into memory, runs every tracker on the same detections
timing only its update calls (camera motion included, decoding excluded), scores all of
them with TrackEval, and prints markdown tables: trackers on COMBINED, per sequence, and
the camera-motion estimators' error against camera/homographies.txt.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agrisort_logs.count import stitch_rows  # noqa: E402
from agrisort_logs.evaluate import EvalReport, evaluate  # noqa: E402
from agrisort_logs.mot import (  # noqa: E402
    FrameDetections,
    SequenceInfo,
    find_sequences,
    frame_paths,
    read_detections,
    read_sequence_info,
    write_results,
)
from agrisort_logs.pipeline.sequence import backfill_rows, tracks_to_rows  # noqa: E402
from benchmarks.breakdown import (  # noqa: E402
    Breakdown,
    print_by_variety,
    print_table,
    sequence_breakdown,
    variety,
)
from benchmarks.loopmetrics import WalkLoops, print_row_frame  # noqa: E402
from tracker import CMC_METHODS, AgriSORT, LoopStats, TrackerConfig, make_estimator  # noqa: E402

DEFAULT_CACHE = (
    Path(os.environ.get("AGRISORT_CACHE", Path.home() / ".cache" / "agrisort-logs")) / "vinesim-bench"
)


def render(shared: Path, cache: Path, spec: Path | None = None) -> None:
    """Render ``spec`` (default: bench.json) into ``cache`` unless a complete rendering is there."""
    spec = spec or shared / "vinesim" / "bench.json"
    names = [s["name"] for s in json.loads(spec.read_text())]
    if all((cache / n / "seqinfo.ini").is_file() for n in names):
        return
    tmp = cache.with_name(cache.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"rendering {spec} into {cache} ...", flush=True)
    subprocess.run(
        [
            sys.executable,
            str(shared / "vinesim" / "vinesim.py"),
            "--rows",
            str(shared / "vinesim" / "rows"),
            "--spec",
            str(spec),
            "--out",
            str(tmp),
        ],
        check=True,
    )
    shutil.rmtree(cache, ignore_errors=True)
    tmp.rename(cache)


def slug(name: str) -> str:
    """A tracker's name as a folder name."""
    return name.replace(", ", "_").replace(" ", "_").replace("(", "").replace(")", "")


def load_frames(info: SequenceInfo) -> list[np.ndarray]:
    frames = []
    for p in frame_paths(info):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"{p}: cannot decode; delete {info.path.parent} to render it again")
        frames.append(img)
    return frames


Runner = Callable[[SequenceInfo, list[np.ndarray], dict[int, FrameDetections]], tuple[list, float]]


def ours(
    preset: str,
    cmc: str = "lk-affine",
    motions_out: dict[str, list] | None = None,
    stitch_out: dict[str, tuple[int, float]] | None = None,
    true_motion: bool = False,
    loops_out: dict[str, WalkLoops] | None = None,
    **options: object,
) -> Runner:
    """Run an AgriSORT preset; ``motions_out`` and ``stitch_out`` collect, per sequence, every frame's
    camera motion and (tracks before stitching, the stitching's seconds, the global alignment included),
    ``loops_out`` the loop closures. ``true_motion``: an oracle given camera/homographies.txt instead of
    estimating (what perfect re-registration could give)."""

    def run(
        info: SequenceInfo, frames: list[np.ndarray], dets: dict[int, FrameDetections]
    ) -> tuple[list, float]:
        config = replace(TrackerConfig.preset(preset, cmc=cmc, **options), fps=info.frame_rate)
        tracker = AgriSORT(config)
        rows: list = []
        motions = []
        spent = 0.0
        truth = _truth(info) if true_motion else None
        for k, frame in enumerate(frames, start=1):
            d = dets.get(k, FrameDetections.empty())
            t0 = time.perf_counter()
            tracks = tracker.update(
                d.boxes,
                d.scores,
                None if truth is not None else frame,
                timestamp=(k - 1) / info.frame_rate,
                motion=None if truth is None else truth[k - 1],
                image_size=(info.width, info.height),
            )
            spent += time.perf_counter() - t0
            rows.extend(tracks_to_rows(tracks))
            motions.append(tracks.motion.matrix)
        t0 = time.perf_counter()  # the end of the recording: the tracks it cut short (end_confirm)
        rows.extend(backfill_rows(tracker.finish()))
        spent += time.perf_counter() - t0
        if motions_out is not None:
            motions_out[info.name] = motions
        if loops_out is not None:
            stats = tracker.loops.stats if tracker.loops is not None else LoopStats()
            loops_out[info.name] = WalkLoops(motions, list(tracker.closures), stats)
        if config.offline_stitch:  # the offline pass is part of the default preset, timed with it
            t0 = time.perf_counter()
            rows, stitched = stitch_rows(
                rows, motions, config, (info.width, info.height), tracker.closures
            )
            spent += time.perf_counter() - t0
            if stitch_out is not None:
                stitch_out[info.name] = (stitched.tracks_before, time.perf_counter() - t0)
        return rows, spent

    return run


def _truth(info: SequenceInfo) -> np.ndarray:
    """The sequence's true previous -> current camera motion per frame (camera/homographies.txt)."""
    return np.loadtxt(info.path / "camera" / "homographies.txt", delimiter=",")[:, 1:].reshape(-1, 3, 3)


def peer(name: str) -> Runner:
    from benchmarks.peers import make_peer

    def run(
        info: SequenceInfo, frames: list[np.ndarray], dets: dict[int, FrameDetections]
    ) -> tuple[list, float]:
        tracker = make_peer(name, info.frame_rate)
        rows: list = []
        spent = 0.0
        for k, frame in enumerate(frames, start=1):
            d = dets.get(k, FrameDetections.empty())
            arr = np.concatenate([d.boxes, d.scores[:, None]], axis=1)
            t0 = time.perf_counter()
            out = tracker.update(arr, frame if tracker.needs_frames else None)
            spent += time.perf_counter() - t0
            for x1, y1, x2, y2, tid in out:
                rows.append((k, int(tid), float(x1), float(y1), float(x2 - x1), float(y2 - y1), 1.0))
        return rows, spent

    return run


def cmc_errors(frames: list[np.ndarray], truth: np.ndarray, method: str) -> tuple[list[float], float, int]:
    """Mean grid-point error (px) per frame of one estimator, its time, and its failures."""
    h, w = frames[0].shape[:2]
    gx, gy = np.meshgrid(np.linspace(0, w, 17), np.linspace(0, h, 10))
    grid = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)

    def proj(m: np.ndarray) -> np.ndarray:
        q = grid @ m.T
        return q[:, :2] / q[:, 2:]

    est = make_estimator(method)
    errors, spent, failed = [], 0.0, 0
    for k, frame in enumerate(frames):
        t0 = time.perf_counter()
        m = est.estimate(frame)
        spent += time.perf_counter() - t0
        if k == 0:
            continue
        if not m.ok:
            failed += 1
            continue
        errors.append(float(np.linalg.norm(proj(m.matrix) - proj(truth[k]), axis=1).mean()))
    return errors, spent, failed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--cache", type=Path, default=DEFAULT_CACHE, help=f"rendered sequences (default {DEFAULT_CACHE})"
    )
    ap.add_argument(
        "--shared", type=Path, default=REPO.parent / "shared", help="the shared folder with vinesim/"
    )
    ap.add_argument(
        "--spec",
        type=Path,
        default=None,
        help="a vinesim spec to render instead of bench.json (benchmarks/xval.json, xval_extra.json or "
        "xval_fresh.json: cross-validation rows, one vine variety each); give it its own --cache",
    )
    ap.add_argument("--no-peers", action="store_true", help="run only AgriSORT")
    ap.add_argument(
        "--all-cmc", action="store_true", help="also run the default preset with every CMC variant"
    )
    args = ap.parse_args()

    render(args.shared, args.cache, args.spec)
    infos = [read_sequence_info(s) for s in find_sequences([args.cache])]
    motions: dict[str, list] = {}  # the default preset's per-frame camera motion, for the row-frame drift
    stitching: dict[str, tuple[int, float]] = {}
    walks: dict[str, WalkLoops] = {}
    runners: dict[str, Runner] = {
        "AgriSORT default": ours("default", motions_out=motions, stitch_out=stitching, loops_out=walks),
        "AgriSORT default, no loop closing": ours("default", loop_closure=False),
        "AgriSORT paper": ours("paper"),
        "AgriSORT default, true motion (oracle)": ours("default", true_motion=True),
    }
    if args.all_cmc:
        for m in CMC_METHODS[1:4]:
            runners[f"AgriSORT default ({m})"] = ours("default", m)
    if not args.no_peers:
        from benchmarks.peers import available_peers

        for name in available_peers():
            runners[name] = peer(name)
    results = args.cache.with_name(args.cache.name + "-results")
    timing = {name: [0.0, 0] for name in runners}
    cmc = {m: ([], 0.0, 0, 0) for m in CMC_METHODS if m != "none"}
    for info in infos:
        frames = load_frames(info)
        dets = read_detections(info.path / "det" / "det.txt", info.length)
        for name, run in runners.items():
            rows, spent = run(info, frames, dets)
            write_results(results / slug(name) / f"{info.name}.txt", rows)
            timing[name][0] += spent
            timing[name][1] += len(frames)
            print(f"  {info.name}: {name}: {len(frames) / spent:.1f} frames/s", file=sys.stderr, flush=True)
        truth = _truth(info)
        for m in cmc:
            errs, spent, failed = cmc_errors(frames, truth, m)
            e0, s0, f0, n0 = cmc[m]
            cmc[m] = (e0 + errs, s0 + spent, f0 + failed, n0 + len(frames))
        del frames

    reports: dict[str, EvalReport] = {}
    for name in runners:
        reports[name] = evaluate(args.cache, results / slug(name))

    spec_name = args.spec.name if args.spec else "bench.json"
    print(
        f"\nTracking on vinesim {spec_name}, COMBINED ({sum(i.length for i in infos)} frames, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; frames/s = tracker update "
        "calls only, camera motion included, decoding excluded)\n"
    )
    print("| tracker | HOTA | IDF1 | MOTA | FP | FN | IDs | MT | ML | tracks / GT | count error | frames/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, rep in reports.items():
        c = rep.combined
        fps = timing[name][1] / timing[name][0]
        print(
            f"| {name} | {c.hota * 100:.2f} | {c.idf1 * 100:.2f} | {c.mota * 100:.2f} | {c.fp} | {c.fn} | "
            f"{c.ids} | {c.mt} | {c.ml} | {c.track_ids} / {c.gt_ids} | "
            f"{c.count_error * 100:+.1f}% | {fps:.1f} |"
        )
    print("\nPer sequence (HOTA / IDF1 / MOTA)\n")
    names = [i.name for i in infos]
    print("| tracker | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for name, rep in reports.items():
        by = {s.name: s for s in rep.sequences}
        cells = [f"{by[n].hota * 100:.1f} / {by[n].idf1 * 100:.1f} / {by[n].mota * 100:.1f}" for n in names]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(
        "\nCamera motion against camera/homographies.txt "
        "(mean error over a 17x10 grid of image points, per frame)\n"
    )
    print("| estimator | median px | p95 px | failed frames | frames/s |")
    print("|---|---|---|---|---|")
    for m, (errs, spent, failed, n) in cmc.items():
        e = np.array(errs)
        print(f"| {m} | {np.median(e):.3f} | {np.percentile(e, 95):.3f} | {failed} | {n / spent:.1f} |")
    drift = print_drift(infos, motions)
    print_row_frame(infos, walks)
    oracle = "AgriSORT default, true motion (oracle)"
    exact = [sequence_breakdown(i.path, results / slug(oracle) / f"{i.name}.txt") for i in infos]
    default = print_breakdown(infos, results / slug("AgriSORT default"), drift, stitching, exact)
    print(f"\n{oracle}: the same count, the camera motion known exactly (drift 0)\n")
    print_table(exact)
    spec = json.loads((args.spec or args.shared / "vinesim" / "bench.json").read_text())
    kinds = {s["name"]: variety(s.get("photos", [])) for s in spec}
    print(
        "\nThe count by vine variety (the cross-validation unit: a setting is chosen on one variety and "
        "checked on the other)\n"
    )
    print_by_variety({"AgriSORT default": default, oracle: exact}, kinds)


def row_frame_drift(estimated: list[np.ndarray], truth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Per frame, the mean distance (first-frame pixels) between where the estimated and the true chained
    motion put a 17x10 grid of the frame's points in the row frame (the first frame)."""
    xs, ys = np.meshgrid(np.linspace(0, width, 17), np.linspace(0, height, 10))
    pts = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    est, true = np.eye(3), np.eye(3)
    out = []
    for k, (m, t) in enumerate(zip(estimated, truth, strict=True)):
        if k:
            est, true = m @ est, t @ true
        a, b = np.linalg.inv(est) @ pts, np.linalg.inv(true) @ pts
        out.append(float(np.mean(np.hypot(a[0] / a[2] - b[0] / b[2], a[1] / a[2] - b[1] / b[2]))))
    return np.array(out)


def print_breakdown(
    infos: list[SequenceInfo],
    results: Path,
    drift: dict[str, np.ndarray],
    stitching: dict[str, tuple[int, float]],
    oracle: list[Breakdown],
) -> list[Breakdown]:
    """The default preset's count explained per sequence (benchmarks/breakdown.py), with its drift, the
    stitching pass's own time and the oracle gap (absolute count error with the estimated motion minus
    with the true motion); returns the breakdowns."""
    items = [sequence_breakdown(i.path, results / f"{i.name}.txt") for i in infos]
    frames = {i.name: i.length for i in infos}
    before = {n: str(b) for n, (b, _) in stitching.items()}
    before["all"] = str(sum(b for b, _ in stitching.values()))
    ms = {n: f"{s * 1e3:.1f}" for n, (_, s) in stitching.items()}
    ms["all"] = f"{sum(s for _, s in stitching.values()) * 1e3:.1f}"
    per_frame = {n: f"{s * 1e6 / frames[n]:.0f}" for n, (_, s) in stitching.items()}
    med = {n: f"{np.median(d):.1f}" for n, d in drift.items()}
    exact = {b.name: b.count_error for b in oracle}
    gap = {b.name: f"{abs(b.count_error) - abs(exact[b.name]):+d}" for b in items if b.name in exact}
    gap["all"] = f"{sum(abs(b.count_error) for b in items) - sum(abs(e) for e in exact.values()):+d}"
    print(
        "\nThe default preset's count explained (each track id belongs to the bunch it matched, IoU >= 0.5, "
        "in "
        "most of its frames; splits: extra ids of a bunch; merges: ids over more than one bunch; false: ids "
        "that matched none; missed: bunches no id belongs to; final ids - GT = splits + false - missed)\n"
    )
    print_table(
        items,
        {
            "oracle error": {n: f"{e:+d}" for n, e in exact.items()},
            "oracle gap": gap,
            "ids before stitching": before,
            "drift median px": med,
            "stitching ms": ms,
            "stitching us/frame": per_frame,
        },
    )
    return items


def print_drift(infos: list[SequenceInfo], motions: dict[str, list]) -> dict[str, np.ndarray]:
    print(
        "\nRow-frame drift of the default preset's chained camera motion against the chained "
        "camera/homographies.txt (mean over a 17x10 grid, in first-frame pixels)\n"
    )
    out: dict[str, np.ndarray] = {}
    print("| sequence | frames | median px | p95 px | max px | last frame px |")
    print("|---|---|---|---|---|---|")
    for info in infos:
        if info.name not in motions:
            continue
        truth = _truth(info)
        d = row_frame_drift(motions[info.name], truth, info.width, info.height)
        print(
            f"| {info.name} | {len(d)} | {np.median(d):.1f} | {np.percentile(d, 95):.1f} | {d.max():.1f} "
            f"| {d[-1]:.1f} |"
        )
        out[info.name] = d
    return out


if __name__ == "__main__":
    main()
