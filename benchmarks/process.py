"""End-to-end ``process`` benchmark: a long 1280x720 recording in, annotated recording and tables out.

    python benchmarks/process.py [--frames N] [--short-frames S] [--raw-frames M] [--repeat R]
                                 [--quick] [--no-peers] [--json FILE] [--cache DIR] [--shared DIR]

Renders vinesim's bench.json (once, with the tracking benchmark's helpers), chains its sequences into
one long MOT sequence of symlinked frames with a renumbered det.txt, and converts that (once, cached)
into MCAP recordings with a Detection2DArray topic: N frames of JPEG CompressedImage (the file bytes as
they are), a shorter S-frame copy (peak memory must not grow with the length), and M frames of raw rgb8
Image (2.7 MB a frame; scaled down to fit the free disk). Every case then runs in a fresh Python
process, so that its peak RSS (VmHWM) is its own:

* ``process``: :func:`agrisort_logs.process.process_recording` with the default options, timed end to
  end (reading, deserialising, decoding, tracking, writing annotated.mcap and the Parquet tables);
* peers on the same file: ``decode`` (mcap's reader, deserialise, ``cv2.imdecode`` at full size in
  colour, or ``frombuffer`` + ``cvtColor`` for rgb8: the decoding reference), ``decode-as-process`` (the
  grey, reduced-size decode that process does), ``copy`` (mcap's reader into mcap's writer: the I/O
  floor) and ``rosbags`` (rosbags' rosbag2 reader, deserialise, imdecode).

Prints markdown tables (cases; the process runs' timings breakdown from summary.json) and, with
``--json``, writes every result to a file. All data goes under the cache folder (``$AGRISORT_CACHE``
or ``~/.cache/agrisort-logs``), never into the repository. To profile one case::

    python -m cProfile -s cumtime benchmarks/process.py --child process --input REC --out DIR
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CACHE_ROOT = Path(os.environ.get("AGRISORT_CACHE", Path.home() / ".cache" / "agrisort-logs"))
DEFAULT_CACHE = CACHE_ROOT / "process-bench"
FPS = 30
DET_LATENCY_MS = 50  # the detector's output is logged 1.5 frames after its image, as on a robot
RAW_FRAME_BYTES = 1280 * 720 * 3
PEERS = {"jpeg": ("decode", "decode-as-process", "copy", "rosbags"), "rgb8": ("decode", "copy", "rosbags")}


# ----------------------------------------------------------------------------- children (one case each)


def _rss_now_mb(field: str = "VmRSS") -> float:
    """This process's resident set (VmRSS) or its peak so far (VmHWM), in MiB.

    VmHWM rather than ``ru_maxrss``: Linux carries the parent's peak RSS across fork/vfork + exec into
    the child's ``ru_maxrss`` (and RUSAGE_CHILDREN is the maximum over all children), so those would
    report the benchmark driver's memory, not the case's.
    """
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return 0.0


def _child(kind: str, inp: Path, out: Path) -> dict[str, Any]:
    """Run one case in this process and return what it measured."""
    t_imp = time.perf_counter()
    import cv2
    import numpy as np

    result: dict[str, Any] = {"kind": kind}
    m: Any  # a deserialised message
    if kind == "process":
        from agrisort_logs.pipeline.process import ProcessOptions, process_recording

        result["rss_after_imports_mb"] = _rss_now_mb()
        result["import_s"] = time.perf_counter() - t_imp
        t0 = time.perf_counter()
        summary = process_recording(inp, out, ProcessOptions())
        result["wall_s"] = time.perf_counter() - t0
        cam = summary.cameras[0]
        result["frames"] = cam.frames_decoded
        result["frames_skipped"] = cam.frames_skipped
        result["frames_without_detections"] = cam.frames_without_detections
        result["tracks"] = cam.tracks
        result["track_rows"] = cam.track_rows
        result["timings_s"] = summary.timings_s
        outs = {k: Path(v) for k, v in summary.outputs.items() if k != "summary"}
        result["output_bytes"] = {k: p.stat().st_size for k, p in outs.items()}
    elif kind in ("decode", "decode-as-process", "copy"):
        from mcap.reader import make_reader

        from agrisort_logs.rosmsgs import make_typestore

        store = make_typestore(2)  # humble + vision_msgs
        result["rss_after_imports_mb"] = _rss_now_mb()
        result["import_s"] = time.perf_counter() - t_imp
        frames = 0
        t0 = time.perf_counter()
        with inp.open("rb") as fh:
            reader = make_reader(fh)
            if kind == "copy":
                from mcap.writer import CompressionType, Writer

                stats = reader.get_summary()
                comp = ""
                if stats is not None and stats.chunk_indexes:
                    comp = stats.chunk_indexes[0].compression
                kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
                out.mkdir(parents=True, exist_ok=True)
                with (out / "copy.mcap").open("wb") as wfh:
                    w = Writer(wfh, chunk_size=1 << 20, compression=kinds[comp])
                    w.start(profile="ros2", library="process-bench")
                    schemas: dict[int, int] = {}
                    chans: dict[int, int] = {}
                    for schema, channel, msg in reader.iter_messages():
                        if channel.id not in chans:
                            if schema is not None and schema.id not in schemas:
                                schemas[schema.id] = w.register_schema(
                                    schema.name, schema.encoding, schema.data
                                )
                            chans[channel.id] = w.register_channel(
                                channel.topic,
                                channel.message_encoding,
                                schemas[schema.id] if schema is not None else 0,
                                dict(channel.metadata),
                            )
                        w.add_message(
                            chans[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence
                        )
                        if schema is not None and schema.name.endswith("Image"):
                            frames += 1
                    w.finish()  # type: ignore[no-untyped-call]
                result["output_bytes"] = {"copy": (out / "copy.mcap").stat().st_size}
            else:
                grey_reduce = kind == "decode-as-process"
                for schema, _channel, msg in reader.iter_messages():
                    name = schema.name if schema is not None else ""
                    if name == "sensor_msgs/msg/CompressedImage":
                        m = store.deserialize_cdr(msg.data, name)
                        flag = cv2.IMREAD_REDUCED_GRAYSCALE_2 if grey_reduce else cv2.IMREAD_COLOR
                        img = cv2.imdecode(m.data, flag)
                        assert img is not None
                        frames += 1
                    elif name == "sensor_msgs/msg/Image":
                        m = store.deserialize_cdr(msg.data, name)
                        rgb = np.frombuffer(m.data, np.uint8).reshape(m.height, m.step)[:, : m.width * 3]
                        img = cv2.cvtColor(rgb.reshape(m.height, m.width, 3), cv2.COLOR_RGB2BGR)
                        frames += 1
                    elif name.endswith("Detection2DArray"):
                        store.deserialize_cdr(msg.data, name)
        result["wall_s"] = time.perf_counter() - t0
        result["frames"] = frames
    elif kind == "rosbags":
        from rosbags.rosbag2 import Reader

        from agrisort_logs.rosmsgs import make_typestore

        store = make_typestore(2)
        result["rss_after_imports_mb"] = _rss_now_mb()
        result["import_s"] = time.perf_counter() - t_imp
        frames = 0
        t0 = time.perf_counter()
        with Reader(inp) as bag:
            for conn, _t, raw in bag.messages():
                m = store.deserialize_cdr(raw, conn.msgtype)
                if conn.msgtype == "sensor_msgs/msg/CompressedImage":
                    img = cv2.imdecode(m.data, cv2.IMREAD_COLOR)
                    assert img is not None
                    frames += 1
                elif conn.msgtype == "sensor_msgs/msg/Image":
                    rgb = np.frombuffer(m.data, np.uint8).reshape(m.height, m.step)[:, : m.width * 3]
                    img = cv2.cvtColor(rgb.reshape(m.height, m.width, 3), cv2.COLOR_RGB2BGR)
                    frames += 1
        result["wall_s"] = time.perf_counter() - t0
        result["frames"] = frames
    else:
        raise SystemExit(f"unknown case kind {kind!r}")
    ru = resource.getrusage(resource.RUSAGE_SELF)
    result["peak_rss_mb"] = _rss_now_mb("VmHWM")
    result["ru_maxrss_mb"] = ru.ru_maxrss / 1024
    result["cpu_s"] = ru.ru_utime + ru.ru_stime
    return result


# ----------------------------------------------------------------------------- building the recordings


def det_lines_by_frame(path: Path) -> dict[int, list[str]]:
    """A det.txt's lines by frame number, each without its frame field (to write them renumbered)."""
    by_frame: dict[int, list[str]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            f, rest = line.split(",", 1)
            by_frame.setdefault(int(f), []).append(rest)
    return by_frame


def _combined_sequence(bench: Path, dest: Path, n: int) -> Path:
    """One MOT sequence of ``n`` frames: bench.json's sequences chained (and repeated) as symlinks."""
    from agrisort_logs.mot import find_sequences, frame_paths, read_sequence_info

    seq = dest / f"chained-{n}"
    if (seq / "seqinfo.ini").is_file():
        return seq
    tmp = seq.with_name(seq.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "img1").mkdir(parents=True)
    (tmp / "det").mkdir()
    infos = [read_sequence_info(s) for s in find_sequences([bench])]
    k = 0
    with (tmp / "det" / "det.txt").open("w") as det:
        while k < n:
            for info in infos:
                by_frame = det_lines_by_frame(info.path / "det" / "det.txt")
                for i, p in enumerate(frame_paths(info), start=1):
                    if k >= n:
                        break
                    k += 1
                    (tmp / "img1" / f"{k:06d}.jpg").symlink_to(p.resolve())
                    for rest in by_frame.get(i, []):
                        det.write(f"{k},{rest}\n")
                if k >= n:
                    break
    (tmp / "seqinfo.ini").write_text(
        "[Sequence]\nname=chained\nimDir=img1\n"
        f"frameRate={FPS}\nseqLength={n}\nimWidth=1280\nimHeight=720\nimExt=.jpg\n"
    )
    shutil.rmtree(seq, ignore_errors=True)
    tmp.rename(seq)
    return seq


def _recording(seq: Path, dest: Path, image: str, n: int, compression: str | None) -> Path:
    """The cached recording of the first ``n`` frames of ``seq`` (built when missing)."""
    from converters.recording import sequence_to_recording

    out = dest / f"{image}-{n}-{compression or 'none'}-lat{DET_LATENCY_MS}ms.mcap"
    if out.is_file():
        return out
    print(f"writing {out} ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    sequence_to_recording(
        seq,
        out,
        fmt="mcap",
        image=image,
        max_frames=n,
        detections_latency_ns=DET_LATENCY_MS * 1_000_000,
        compression=compression,
    )
    print(f"  {out.stat().st_size / 1e6:.0f} MB in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return out


def _fit_raw(n: int, dest: Path) -> int:
    """Raw frames that fit: input + output + the copy peer's output, with 2 GB to spare."""
    dest.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(dest).free
    fits = max(0, (free - 2_000_000_000) // (3 * RAW_FRAME_BYTES))
    if fits < n:
        print(f"only {free / 1e9:.1f} GB free: {fits} raw frames instead of {n}", file=sys.stderr)
    return int(min(n, fits))


# ----------------------------------------------------------------------------- running and reporting


def _run_case(kind: str, inp: Path, out: Path, keep: bool) -> dict[str, Any]:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, __file__, "--child", kind, "--input", str(inp), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"case {kind} on {inp.name} failed (exit {proc.returncode})")
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    result["process_wall_s"] = elapsed
    result["input"] = str(inp)
    result["input_bytes"] = inp.stat().st_size
    if not keep:
        shutil.rmtree(out, ignore_errors=True)
    return result


def _mb(n: float) -> str:
    return f"{n / 1e6:.1f} MB" if n < 1e9 else f"{n / 1e9:.2f} GB"


def _row(name: str, r: dict[str, Any]) -> str:
    fps = r["frames"] / r["wall_s"]
    out = r.get("output_bytes")
    ratio = f"{sum(out.values()) / r['input_bytes']:.3f}" if out else "-"
    notes = [f"input {_mb(r['input_bytes'])}", f"{r['cpu_s'] / r['process_wall_s']:.2f} cores busy"]
    notes.append(f"RSS after imports {r['rss_after_imports_mb']:.0f} MB")
    if r["kind"] == "process":
        ob = r["output_bytes"]
        added = sum(ob.values()) - r["input_bytes"]
        notes.append(
            f"annotated +{_mb(ob['annotated'] - r['input_bytes'])}, "
            f"parquet {_mb(ob['tracks'] + ob['detections'])} (output +{_mb(added)})"
        )
        notes.append(f"{r['tracks']} tracks")
        if r["frames_skipped"] or r["frames_without_detections"]:
            notes.append(f"skipped {r['frames_skipped']}, unpaired {r['frames_without_detections']}")
    return f"| {name} | {r['frames']} | {fps:.1f} | {r['peak_rss_mb']:.0f} | {ratio} | {'; '.join(notes)} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=3000, help="frames of the long JPEG recording (3000)")
    ap.add_argument("--short-frames", type=int, default=1000, help="frames of the short JPEG copy (1000)")
    ap.add_argument("--raw-frames", type=int, default=600, help="frames of the raw rgb8 recording (600)")
    ap.add_argument("--repeat", type=int, default=1, help="process the long JPEG recording this many times")
    ap.add_argument(
        "--compression", choices=("none", "zstd", "lz4"), default="none", help="MCAP chunk compression"
    )
    ap.add_argument("--quick", action="store_true", help="small sizes (500 / 200 / 100 frames)")
    ap.add_argument("--no-peers", action="store_true", help="run only process_recording")
    ap.add_argument("--keep", action="store_true", help="keep the outputs (under the cache's out/)")
    ap.add_argument("--json", type=Path, help="also write every result to this file")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help=f"(default {DEFAULT_CACHE})")
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared", help="the folder with vinesim/")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--input", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.child:
        print(json.dumps(_child(args.child, args.input, args.out)))
        return

    from benchmarks.tracking import DEFAULT_CACHE as BENCH
    from benchmarks.tracking import render

    if args.quick:
        args.frames, args.short_frames, args.raw_frames = 500, 200, 100
    t_all = time.perf_counter()
    render(args.shared, BENCH)
    comp = None if args.compression == "none" else args.compression
    data = args.cache / "data"
    raw_n = _fit_raw(args.raw_frames, data)
    seq = _combined_sequence(BENCH, data, max(args.frames, args.short_frames, raw_n))
    recs = {
        "jpeg": _recording(seq, data, "jpeg", args.frames, comp),
        "jpeg short": _recording(seq, data, "jpeg", args.short_frames, comp),
    }
    if raw_n:
        recs["rgb8"] = _recording(seq, data, "rgb8", raw_n, comp)

    plan: list[tuple[str, str, Path]] = []
    for i in range(args.repeat):
        plan.append(
            (
                f"process jpeg {args.frames}" + (f" (run {i + 1})" if args.repeat > 1 else ""),
                "process",
                recs["jpeg"],
            )
        )
    plan.append((f"process jpeg {args.short_frames}", "process", recs["jpeg short"]))
    if not args.no_peers:
        plan += [(f"peer {p} jpeg {args.frames}", p, recs["jpeg"]) for p in PEERS["jpeg"]]
    if "rgb8" in recs:
        plan.append((f"process rgb8 {raw_n}", "process", recs["rgb8"]))
        if not args.no_peers:
            plan += [(f"peer {p} rgb8 {raw_n}", p, recs["rgb8"]) for p in PEERS["rgb8"]]

    results: dict[str, dict[str, Any]] = {}
    for name, kind, rec in plan:
        r = _run_case(kind, rec, args.cache / "out" / name.replace(" ", "_"), args.keep)
        results[name] = r
        print(
            f"  {name}: {r['frames'] / r['wall_s']:.1f} frames/s, {r['peak_rss_mb']:.0f} MB",
            file=sys.stderr,
            flush=True,
        )
    total = time.perf_counter() - t_all

    host = f"{platform.node()}, {os.cpu_count()} cores, python {platform.python_version()}"
    print(f"\n## process benchmark ({host})\n")
    print(
        f"1280x720 at {FPS} fps, vinesim bench.json chained; detections logged {DET_LATENCY_MS} ms after "
        f"their image; MCAP chunk compression {args.compression}. frames/s: frames over the wall time of "
        "the call (process: process_recording, from opening to summary.json; peers: their loop). Peak RSS: "
        "the case's own process (VmHWM, MiB). output/input: annotated.mcap + tracks.parquet + "
        "detections.parquet over the input file.\n"
    )
    print("| case | frames | frames/s | peak RSS MB | output/input size | notes |")
    print("|---|---|---|---|---|---|")
    for name, r in results.items():
        print(_row(name, r))
    keys = ["read_copy", "deserialise", "decode", "motion", "decode_wait", "track", "write", "total"]
    print("\n### process timings (summary.json timings_s; ms per frame in brackets)\n")
    print("| case | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    for name, r in results.items():
        if r["kind"] != "process":
            continue
        t, n = r["timings_s"], max(1, r["frames"])
        print(
            f"| {name} | "
            + " | ".join(f"{t.get(k, 0):.2f} ({1000 * t.get(k, 0) / n:.2f})" for k in keys)
            + " |"
        )
    print(
        "\ndecode runs on a worker thread and the camera motion (motion) on another, overlapping the main "
        "thread; decode_wait is the main thread's wait for them. read_copy: reading and copying every "
        "message into annotated.mcap.\n"
    )
    print(f"benchmark wall time {total:.0f} s (building the recordings included when they were missing)")
    if args.json:
        args.json.write_text(json.dumps({"results": results, "wall_s": total}, indent=2))


if __name__ == "__main__":
    main()
