"""Per-row count benchmark: the whole tool, end to end, on vinesim rows and the built-in demo row.

    python benchmarks/rows.py [--cache DIR] [--shared DIR] [--all] [--keep DIR]

Renders ../shared/vinesim/bench.json into the tracking benchmark's cache (once, with its ``render``),
then treats each chosen sequence (Passes1 and Row1; every sequence with ``--all``) and the built-in
demo row as one recording of one vineyard row, the way a user runs the tool: converts it into a ROS 2
MCAP with a Detection2DArray topic (detections logged 20 ms after their image), runs
:func:`agrisort_logs.pipeline.process.process_recording` with the default options, reads the counted
bunches from yield.parquet (cross-checked with bunches.parquet) and compares them with the true count,
the number of distinct ids in the sequence's gt/gt.txt (rows with conf != 0). Prints a markdown table.

Recordings and outputs go into a temporary folder (or ``--keep DIR``), never into the repository.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agrisort_logs.demo import render_demo  # noqa: E402
from agrisort_logs.mot import parse_mot_rows  # noqa: E402
from agrisort_logs.pipeline.process import ProcessOptions, process_recording  # noqa: E402
from benchmarks.tracking import DEFAULT_CACHE, render  # noqa: E402
from converters.recording import sequence_to_recording  # noqa: E402

ROWS = ("Passes1", "Row1")
DET_LATENCY_NS = 20_000_000


@dataclass
class RowResult:
    """One sequence processed as one row."""

    name: str
    frames: int
    true: int
    counted: int
    tracks_before_stitching: int
    frames_per_s: float
    count_s: float | None
    note: str = ""

    @property
    def error(self) -> int:
        return self.counted - self.true


def true_bunches(seq: Path) -> int:
    """Distinct ids among the ground-truth rows with conf != 0."""
    values = parse_mot_rows(seq / "gt" / "gt.txt").values
    return int(np.unique(values[values[:, 6] != 0, 1]).size)


def run_row(seq: Path, work: Path) -> RowResult:
    """Convert ``seq`` into a recording, process it, and count its bunches against the truth."""
    name = seq.name
    rec = sequence_to_recording(
        seq, work / "recordings" / f"{name}.mcap", detections_latency_ns=DET_LATENCY_NS
    )
    process_recording(rec.path, work / "processed", ProcessOptions(), name=name)
    out = work / "processed" / name
    yield_ = pq.read_table(out / "yield.parquet")
    bunches = pq.read_table(out / "bunches.parquet")
    counted = int(pc.sum(yield_.column("bunches")).as_py() or 0)
    notes = []
    if counted != bunches.num_rows:
        notes.append(f"yield sums to {counted}, bunches.parquet has {bunches.num_rows} rows")
    if yield_.num_rows > 1:
        notes.append(f"{yield_.num_rows} yield rows")
    s = json.loads((out / "summary.json").read_text())
    cam = s["cameras"][0]
    timings = s["timings_s"]
    return RowResult(
        name=name,
        frames=int(cam["frames_decoded"]),
        true=true_bunches(seq),
        counted=counted,
        tracks_before_stitching=int(cam["tracks_before_stitching"]),
        frames_per_s=float(timings["frames_per_s"]),
        count_s=timings.get("count"),
        note="; ".join(notes),
    )


def print_table(results: list[RowResult]) -> None:
    print(
        "| row | frames | true bunches | counted bunches | count error | error % "
        "| tracks before stitching | end-to-end frames/s | counting s | notes |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in results:
        pct = f"{100 * r.error / r.true:+.1f}%" if r.true else "n/a"
        count_s = f"{r.count_s:.3f}" if r.count_s is not None else "n/a"
        print(
            f"| {r.name} | {r.frames} | {r.true} | {r.counted} | {r.error:+d} | {pct} "
            f"| {r.tracks_before_stitching} | {r.frames_per_s:.1f} | {count_s} | {r.note} |"
        )
    true = sum(r.true for r in results)
    abs_err = sum(abs(r.error) for r in results)
    pct = f"{100 * abs_err / true:.1f}%" if true else "n/a"
    print(
        f"| **total** | {sum(r.frames for r in results)} | {true} | {sum(r.counted for r in results)} "
        f"| {abs_err} (sum of \\|error\\|) | {pct} | {sum(r.tracks_before_stitching for r in results)} "
        f"| | | |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--cache", type=Path, default=DEFAULT_CACHE, help=f"rendered sequences (default {DEFAULT_CACHE})"
    )
    ap.add_argument(
        "--shared", type=Path, default=REPO.parent / "shared", help="the shared folder with vinesim/"
    )
    ap.add_argument(
        "--all", action="store_true", help="every bench.json sequence, not only " + ", ".join(ROWS)
    )
    ap.add_argument(
        "--keep", type=Path, default=None, help="recordings and outputs go here (default: a temporary folder)"
    )
    args = ap.parse_args()

    render(args.shared, args.cache)
    spec = json.loads((args.shared / "vinesim" / "bench.json").read_text())
    names = [s["name"] for s in spec] if args.all else list(ROWS)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="agrisort-rows-") as tmp:
        work = args.keep or Path(tmp)
        seqs = [args.cache / n for n in names] + [render_demo(work / "demo")]
        results = []
        for seq in seqs:
            print(f"processing {seq.name} ...", file=sys.stderr, flush=True)
            results.append(run_row(seq, work))
    print(f"\n## Per-row counts ({platform.node()}, {platform.processor() or platform.machine()})\n")
    print_table(results)
    print(f"\nran in {time.perf_counter() - t_start:.1f} s (conversion and processing)")


if __name__ == "__main__":
    main()
