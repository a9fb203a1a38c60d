"""Batch benchmark: 8 recordings of 1280x720 JPEG frames on 1 and 2 local workers and a 2-CPU Ray cluster.

    python benchmarks/batch.py [--recordings 8] [--frames 250] [--rounds 1] [--no-ray] [--no-floor]
                               [--cache DIR] [--shared DIR] [--json FILE]

Renders vinesim's bench.json (once, with the tracking benchmark's helpers), chains its sequences and cuts
them into ``--recordings`` slices of ``--frames`` frames, each converted (once, cached under
``$AGRISORT_CACHE/batch-bench`` or ``~/.cache/agrisort-logs/batch-bench``) into an MCAP recording with a
JPEG CompressedImage topic (the file bytes as they are) and a Detection2DArray topic logged 50 ms after
its image. Each case then runs :func:`agrisort_logs.batch.run_batch` over all of them into a fresh
output folder, with the default process options, and reports:

* wall time, from starting the engine (worker processes, or the Ray cluster) to the merged tables;
* the engine's start alone (the Ray cluster's, or nothing for the local pool, whose workers start with
  their first task);
* speed-up over 1 local worker (a floor peer's: over its own 1 worker); frames per second in all, and
  per core (per worker); frames per CPU second of the workers (their user + system time on the tasks:
  what other load on the machine changes least);
* per-task overhead: each task's round trip in the driver minus the time its worker spent on it (the
  first task of each worker pays the worker's start and imports), mean and largest;
* peak memory per worker: the largest VmHWM of the worker processes.

Two peers run on the same recordings, on 1 and 2 plain worker processes (one OpenCV thread each): the
floors of any engine on this machine. ``floor: read + decode`` reads each recording's image messages,
deserialises them and decodes them as ``process`` does (grey, at the reduced JPEG scale); ``floor: +
camera motion`` also estimates the camera motion with the default preset's estimator (Lucas-Kanade,
with the ORB retry), the part of the tracker that the algorithm cannot do without. What ``process``
does beyond them (the detections, the tracker's bookkeeping, the annotated recording, the tables) is
the difference. ``--no-floor`` skips them.

Prints a markdown table and, with ``--json``, writes every result to a file. Nothing goes into the
repository. ``--rounds N`` runs the cases N times in turn (1, 2, Ray; 1, 2, Ray; ...), each speed-up over
the one worker of its own round, and adds the medians: on a machine whose speed wanders between minutes,
the runs closest in time are the ones to compare.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CACHE_ROOT = Path(os.environ.get("AGRISORT_CACHE", Path.home() / ".cache" / "agrisort-logs"))
DEFAULT_CACHE = CACHE_ROOT / "batch-bench"
DET_LATENCY_MS = 50
MEDIAN_KEYS = ("speed_up", "frames_per_s", "frames_per_s_per_core", "frames_per_cpu_s")
FLOORS = {"floor-decode": "floor: read + decode", "floor-motion": "floor: + camera motion"}
"""The peer cases: what each does is in the module's docstring."""


def _slices(bench: Path, dest: Path, n_recs: int, frames: int) -> list[Path]:
    """``n_recs`` MOT sequences of ``frames`` frames each: bench.json's sequences chained and cut."""
    from agrisort_logs.mot import find_sequences, frame_paths, read_sequence_info
    from benchmarks.process import det_lines_by_frame

    infos = [read_sequence_info(s) for s in find_sequences([bench])]
    chained: list[tuple[Path, list[str], float]] = []  # frame, its det.txt lines (without frame), fps
    for info in infos:
        by_frame = det_lines_by_frame(info.path / "det" / "det.txt")
        for i, p in enumerate(frame_paths(info), start=1):
            chained.append((p.resolve(), by_frame.get(i, []), info.frame_rate))
    need = n_recs * frames
    if len(chained) < need:
        chained = (chained * (need // len(chained) + 1))[:need]  # repeated where the bench is short
    out = []
    for k in range(n_recs):
        seq = dest / f"slice-{k}-of-{n_recs}x{frames}"
        out.append(seq)
        if (seq / "seqinfo.ini").is_file():
            continue
        tmp = seq.with_name(seq.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / "img1").mkdir(parents=True)
        (tmp / "det").mkdir()
        part = chained[k * frames : (k + 1) * frames]
        with (tmp / "det" / "det.txt").open("w") as det:
            for j, (path, dets, _) in enumerate(part, start=1):
                (tmp / "img1" / f"{j:06d}.jpg").symlink_to(path)
                det.writelines(f"{j},{rest}\n" for rest in dets)
        (tmp / "seqinfo.ini").write_text(
            f"[Sequence]\nname=slice{k}\nimDir=img1\nframeRate={part[0][2]:g}\nseqLength={frames}\n"
            "imWidth=1280\nimHeight=720\nimExt=.jpg\n"
        )
        tmp.rename(seq)
    return out


def _recordings(seqs: list[Path], dest: Path) -> list[Path]:
    """The cached recording of each slice (built when missing)."""
    from converters.recording import sequence_to_recording

    recs = []
    for seq in seqs:
        rec = dest / f"{seq.name}.mcap"
        recs.append(rec)
        if rec.is_file():
            continue
        print(f"writing {rec} ...", file=sys.stderr, flush=True)
        tmp = rec.with_suffix(".partial.mcap")
        sequence_to_recording(seq, tmp, detections_latency_ns=DET_LATENCY_MS * 1_000_000)
        tmp.rename(rec)
    return recs


def _case(engine: str, workers: int, recs: list[Path], out: Path, temp: Path) -> dict[str, Any]:
    """One batch over every recording into a fresh ``out``."""
    from agrisort_logs.batch import BatchItem, BatchOptions, EngineSettings, create_executor, run_batch
    from agrisort_logs.pipeline.process import ProcessOptions

    shutil.rmtree(out, ignore_errors=True)
    settings = EngineSettings(workers=workers, retries=0, temp_dir=temp if engine == "ray" else None)
    t0 = time.perf_counter()
    executor = create_executor(engine, settings)
    t_start = time.perf_counter() - t0
    try:
        report = run_batch(
            [BatchItem(r) for r in recs],
            ProcessOptions(),
            BatchOptions(out, engine, settings),
            executor=executor,
        )
    finally:
        executor.close()
    wall = time.perf_counter() - t0
    entries = list(report.entries.values())
    failed = [e["name"] for e in entries if e["status"] != "done"]
    if failed:
        raise SystemExit(f"{engine} x{workers}: failed: {failed}")
    overheads = [e["timings_s"]["overhead"] for e in entries]
    return _result(
        engine,
        workers,
        wall,
        t_start,
        [(e["frames"], e["timings_s"]["task"], e["timings_s"]["cpu"]) for e in entries],
        (sum(overheads) / len(overheads), max(overheads)),
        [(e["worker"]["pid"], e["worker"]["peak_rss_mb"]) for e in entries],
    )


def _result(
    engine: str,
    workers: int,
    wall: float,
    start: float,
    tasks: list[tuple[int, float, float]],
    overhead: tuple[float, float] | tuple[None, None],
    procs: list[tuple[int, float]],
) -> dict[str, Any]:
    """One case's row: ``tasks`` are (frames, task s, CPU s), ``procs`` (pid, peak RSS MB) per task."""
    frames = sum(t[0] for t in tasks)
    return {
        "engine": engine,
        "workers": workers,
        "recordings": len(tasks),
        "frames": frames,
        "wall_s": wall,
        "engine_start_s": start,
        "frames_per_s": frames / wall,
        "frames_per_s_per_core": frames / wall / workers,
        "task_s_mean": sum(t[1] for t in tasks) / len(tasks),
        "frames_per_cpu_s": frames / sum(t[2] for t in tasks),
        "overhead_s_mean": overhead[0],  # None for a floor: no engine, no overhead (the table prints "-")
        "overhead_s_max": overhead[1],
        "peak_rss_mb_per_worker": max(rss for _, rss in procs),
        "worker_pids": sorted({pid for pid, _ in procs}),
    }


def _floor_task(path: str, motion: bool) -> dict[str, Any]:
    """One recording's images read, decoded as ``process`` decodes them and (``motion``) registered."""
    import cv2

    from agrisort_logs.batch.task import peak_rss_mb
    from agrisort_logs.pipeline.workers import decode_for_tracking
    from agrisort_logs.recording import MessageDecoder, image_message, open_recording, pick_cameras
    from agrisort_logs.rosmsgs import make_typestore
    from tracker import TrackerConfig
    from tracker.cmc import make_estimator

    cv2.setNumThreads(1)
    config = TrackerConfig.preset("default")
    estimator = make_estimator(config.cmc, config.cmc_work_width, config.cmc_retry)
    t0, c0 = time.perf_counter(), time.process_time()
    rec = open_recording(path)
    frames = 0
    try:
        decoder = MessageDecoder(rec.ros_version, make_typestore(rec.ros_version))
        # the camera that process picks (the only colour image topic), as process picks it
        topics = {t.id: t for t in pick_cameras(rec, decoder, [])}
        for raw in rec.messages(set(topics)):
            topic = topics[raw.topic_id]
            img = image_message(topic.msgtype, decoder.decode(topic, raw.data), encoding=topic.encoding)
            frame = decode_for_tracking(img, config.cmc_work_width)
            if motion:
                estimator.estimate(frame.image)
            frames += 1
    finally:
        rec.close()
    return {
        "frames": frames,
        "task_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "pid": os.getpid(),
        "peak_rss_mb": peak_rss_mb(),
    }


def _floor_case(kind: str, workers: int, recs: list[Path]) -> dict[str, Any]:
    """A peer: every recording through :func:`_floor_task` on ``workers`` fresh processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_floor_task, str(r), kind == "floor-motion") for r in recs]
        done = [f.result() for f in futures]
    wall = time.perf_counter() - t0
    return _result(
        kind,
        workers,
        wall,
        0.0,
        [(d["frames"], d["task_s"], d["cpu_s"]) for d in done],
        (None, None),
        [(d["pid"], d["peak_rss_mb"]) for d in done],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", type=int, default=8, help="recordings in the batch (8)")
    ap.add_argument("--frames", type=int, default=250, help="frames per recording (250)")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray case")
    ap.add_argument("--no-floor", action="store_true", help="skip the two floor peers")
    ap.add_argument(
        "--rounds", type=int, default=1, help="run the cases this many times in turn, and add medians (1)"
    )
    ap.add_argument("--json", type=Path, help="also write every result to this file")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help=f"(default {DEFAULT_CACHE})")
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared", help="the folder with vinesim/")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")

    from benchmarks.tracking import DEFAULT_CACHE as BENCH
    from benchmarks.tracking import render

    render(args.shared, BENCH)
    args.cache.mkdir(parents=True, exist_ok=True)
    recs = _recordings(_slices(BENCH, args.cache, args.recordings, args.frames), args.cache)
    cases = [("local", 1), ("local", 2)] + ([] if args.no_ray else [("ray", 2)])
    if not args.no_floor:
        cases += [(kind, n) for kind in FLOORS for n in (1, 2)]
    results = []
    with tempfile.TemporaryDirectory(prefix="bb", dir="/tmp") as tmp:
        for round_ in range(1, args.rounds + 1):
            for engine, workers in cases:
                print(f"round {round_}: running {engine} x{workers} ...", file=sys.stderr, flush=True)
                out = Path(tmp) / f"out-{engine}-{workers}"
                result = (
                    _floor_case(engine, workers, recs)
                    if engine in FLOORS
                    else _case(engine, workers, recs, out, Path(tmp))
                )
                results.append({"round": round_, **result})
    for r in results:  # over the one worker of the same round: the runs closest in time
        one = (r["engine"], 1) if r["engine"] in FLOORS else ("local", 1)  # a floor: over its own 1
        base = next(b for b in results if b["round"] == r["round"] and (b["engine"], b["workers"]) == one)
        r["speed_up"] = base["wall_s"] / r["wall_s"]
    print(
        f"\nBatch of {args.recordings} recordings x {args.frames} frames, 1280x720 JPEG (vinesim bench.json "
        f"slices), default options; {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}\n"
    )
    rounds = args.rounds > 1
    print(
        ("| round " if rounds else "")
        + "| engine | workers | frames | wall s | engine start s | speed-up | frames/s | frames/s per core "
        "| frames per CPU-s | overhead s/task (mean, max) | peak RSS per worker MB |"
    )
    print("|---" * (12 if rounds else 11) + "|")
    for r in results:
        print(
            (f"| {r['round']} " if rounds else "")
            + f"| {FLOORS.get(r['engine'], r['engine'])} | {r['workers']} | {r['frames']} "
            f"| {r['wall_s']:.1f} "
            f"| {r['engine_start_s']:.1f} "
            f"| {r['speed_up']:.2f}x | {r['frames_per_s']:.0f} | {r['frames_per_s_per_core']:.0f} "
            f"| {r['frames_per_cpu_s']:.0f} "
            f"| {_overhead(r)} | {r['peak_rss_mb_per_worker']:.0f} |"
        )
    if rounds:
        print(f"\nMedians over the {args.rounds} rounds (each speed-up over its own round's one worker)\n")
        print("| engine | workers | speed-up | frames/s | frames/s per core | frames per CPU-s |")
        print("|---|---|---|---|---|---|")
        for engine, workers in cases:
            sel = [r for r in results if r["engine"] == engine and r["workers"] == workers]
            med = {k: statistics.median(r[k] for r in sel) for k in MEDIAN_KEYS}
            print(
                f"| {FLOORS.get(engine, engine)} | {workers} | {med['speed_up']:.2f}x "
                f"| {med['frames_per_s']:.0f} "
                f"| {med['frames_per_s_per_core']:.0f} | {med['frames_per_cpu_s']:.0f} |"
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


def _overhead(r: dict[str, Any]) -> str:
    """The overhead cell: a floor peer has no engine, so none."""
    if r["engine"] in FLOORS:
        return "-"
    return f"{r['overhead_s_mean']:.2f}, {r['overhead_s_max']:.2f}"


if __name__ == "__main__":
    main()
