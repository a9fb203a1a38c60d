"""The built-in default job: the demo row recorded, processed and scored.

:func:`run_demo` turns the row :func:`~agrisort_logs.demo.scene.render_demo` paints into a ROS 2 MCAP field
recording with the robot's other sensors (:mod:`agrisort_logs.demo.sensors`), runs ``process`` on it and
scores the tracks against the ground truth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import numpy as np

from agrisort_logs.demo.scene import render_demo
from agrisort_logs.demo.sensors import (
    CAMERA_SIDE,
    DEPTH_TOPIC,
    GNSS_TOPIC,
    INFO_TOPIC,
    ROW_ID,
    ROW_TOPIC,
    DemoSensors,
)
from agrisort_logs.evaluate import EvalReport
from agrisort_logs.pipeline.process import ProcessOptions, RowOptions

__all__ = ["DemoRun", "demo_run", "run_demo", "yield_with_truth"]


@dataclass(frozen=True)
class DemoRun:
    """What :func:`demo_run` made and found.

    Attributes:
        recording: The demo's field recording (ROS 2 MCAP).
        row_map: The row map (GeoJSON) written beside it.
        frames: Frames processed.
        tracks: Track IDs given out.
        frames_per_s: Frames per second end to end.
        outputs: The processed outputs, by name (``tracks``, ``yield``, ``summary`` ...).
        results: The tracks as MOT results, as scored.
        yield_rows: The yield table per row with the truth beside it (see :func:`yield_with_truth`).
        scores: The tracks scored against the row's ground truth.
    """

    recording: Path
    row_map: Path
    frames: int
    tracks: int
    frames_per_s: float
    outputs: dict[str, str]
    results: Path
    yield_rows: list[dict[str, object]]
    scores: EvalReport

    def as_dict(self) -> dict[str, object]:
        """The run as plain JSON-ready values (paths as strings)."""
        return {
            "recording": str(self.recording),
            "row_map": str(self.row_map),
            "processed": {"frames": self.frames, "tracks": self.tracks, "frames_per_s": self.frames_per_s},
            "outputs": dict(self.outputs),
            "results": str(self.results),
            "yield": self.yield_rows,
            "scores": json.loads(self.scores.to_json()),
        }


def run_demo(out: Path, options: ProcessOptions, report: TextIO) -> EvalReport:
    """Run the demo (:func:`demo_run`) and return its scores.

    Raises:
        AgrisortLogsError: A step cannot be done (``ConversionError`` included).
    """
    return demo_run(out, options, report).scores


def demo_run(out: Path, options: ProcessOptions, report: TextIO) -> DemoRun:
    """Render the demo row, record it as a vineyard robot would, process the recording and score it.

    The recording (ROS 2 MCAP) holds the camera's JPEGs and detections, an aligned 16UC1 depth topic with
    the colour CameraInfo, GNSS fixes along the row map that the demo writes beside it
    (``recordings/rows.geojson``), and a row topic. The scores are printed, then, last, the yield table with
    the truth beside it.

    Args:
        out: Output folder (``sequences/``, ``recordings/``, ``labels/``, ``processed/`` and ``results/``
            under it).
        options: How to process the recording (its row options are set to the demo's sensors).
        report: Where the steps and the yield table are described (the command line's standard output;
            its standard error under ``--json``).

    Returns:
        What was made, the yield table with the truth, and the scores of the tracks against the truth.

    Raises:
        AgrisortLogsError: A step cannot be done (``ConversionError`` included).
    """
    from agrisort_logs.evaluate import evaluate
    from agrisort_logs.pipeline.process import process_recording
    from converters.cvatexport import write_cvat_export
    from converters.recording import sequence_to_recording
    from converters.tables import tracks_to_mot

    seq = render_demo(out / "sequences")
    sensors = DemoSensors(seq)
    row_map = sensors.write_row_map(out / "recordings" / "rows.geojson")
    recording = sequence_to_recording(
        seq,
        out / "recordings" / "demo_row.mcap",
        detections_latency_ns=20_000_000,
        compression="zstd",
        side_topics=sensors.side_topics(),
    )
    print(
        f"demo recording: {recording.path} ({recording.frames} frames {recording.width}x{recording.height}, "
        f"topics {recording.image_topic}, {recording.detections_topic}, {DEPTH_TOPIC}, {INFO_TOPIC}, "
        f"{GNSS_TOPIC}, {ROW_TOPIC}); row map {row_map}",
        file=report,
    )
    labels = out / "labels" / "cvat_export.zip"
    write_cvat_export(seq / "gt" / "gt.txt", labels)
    print(f"labels: {labels} (the row's ground truth as CVAT exports it, MOT 1.1)", file=report)
    options = replace(
        options,
        rows=RowOptions(
            row_topic=ROW_TOPIC,
            gnss_topic=GNSS_TOPIC,
            row_map=row_map,
            depth_topic=DEPTH_TOPIC,
            camera_side=CAMERA_SIDE,
        ),
    )
    summary = process_recording(recording.path, out / "processed", options)
    cam = summary.cameras[0]
    print(
        f"processed: {cam.frames_decoded} frames, {cam.tracks} tracks, "
        f"{summary.timings_s['frames_per_s']:.1f} frames/s end to end",
        file=report,
    )
    for name, path in summary.outputs.items():
        print(f"  {name}: {path}", file=report)
    results = out / "results"
    tracks_to_mot(Path(summary.outputs["tracks"]), results / f"{seq.name}.txt")
    rows = yield_with_truth(Path(summary.outputs["yield"]), seq, sensors)
    scores = evaluate(seq, results)
    print("\ntracks scored against the row's ground truth (TrackEval)\n", file=report)
    print(scores.to_markdown().rstrip(), file=report)
    _print_yield(rows, report)  # last: what the demo is for
    return DemoRun(
        recording=recording.path,
        row_map=row_map,
        frames=cam.frames_decoded,
        tracks=cam.tracks,
        frames_per_s=float(summary.timings_s["frames_per_s"]),
        outputs={name: str(path) for name, path in summary.outputs.items()},
        results=results / f"{seq.name}.txt",
        yield_rows=rows,
        scores=scores,
    )


def yield_with_truth(path: Path, seq: Path, sensors: DemoSensors) -> list[dict[str, object]]:
    """The yield table as processed, with the true count and sizes of the bunches the camera saw.

    Returns:
        One dict per row: ``row_id`` (None: unassigned), ``bunches``, ``true_bunches``, ``bunches_per_m``,
        ``median_width_cm``, ``true_median_width_cm``, ``median_height_cm``, ``true_median_height_cm``.
    """
    import pyarrow.parquet as pq

    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
    seen = np.unique(gt[:, 1]).astype(int)
    sizes = sensors.bunch_sizes(seq)[seen - 1]
    true_w, true_h = float(np.median(sizes[:, 0])), float(np.median(sizes[:, 1]))
    return [
        {
            "row_id": r["row_id"],
            "bunches": r["bunches"],
            "true_bunches": len(seen) if r["row_id"] == ROW_ID else 0,
            "bunches_per_m": r["bunches_per_m"],
            "median_width_cm": r["median_width_cm"],
            "true_median_width_cm": true_w,
            "median_height_cm": r["median_height_cm"],
            "true_median_height_cm": true_h,
        }
        for r in pq.read_table(path).to_pylist()
    ]


def _cell(value: object, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _print_yield(rows: list[dict[str, object]], report: TextIO) -> None:
    """The yield table with the truth beside it, as markdown."""
    print(
        "\nyield per row (processed; truth: the bunches the camera saw)\n\n"
        "| row | bunches | true bunches | bunches/m | median width cm (true) | median height cm (true) |\n"
        "|---|---|---|---|---|---|",
        file=report,
    )
    for r in rows:
        print(
            f"| {r['row_id'] or 'unassigned'} | {r['bunches']} | {r['true_bunches']} | "
            f"{_cell(r['bunches_per_m'], '.2f')} | "
            f"{_cell(r['median_width_cm'], '.1f')} ({_cell(r['true_median_width_cm'], '.1f')}) | "
            f"{_cell(r['median_height_cm'], '.1f')} ({_cell(r['true_median_height_cm'], '.1f')}) |",
            file=report,
        )
    print(file=report)
