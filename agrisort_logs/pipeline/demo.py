"""The built-in default job: a small synthetic vineyard row, recorded, processed and scored.

The demo needs no data: it paints a textured canopy with grape bunches on a long strip,
moves a camera along it (walking, shaking, zooming, and turning back along the row, so
that bunches come into view twice), and writes frames, ground truth, simulated detections
and the true camera motion in the layout that ``agrisort-logs track`` and ``eval`` read
(:func:`render_demo`). :func:`run_demo` turns that row into a ROS 2 MCAP field recording,
runs ``process`` on it and scores the tracks against the ground truth.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.evaluate import EvalReport
from agrisort_logs.pipeline.demosensors import (
    CAMERA_SIDE,
    DEPTH_TOPIC,
    GNSS_TOPIC,
    INFO_TOPIC,
    ROW_ID,
    ROW_TOPIC,
    DemoSensors,
    write_truth,
)
from agrisort_logs.pipeline.process import ProcessOptions, RowOptions

__all__ = ["DemoRun", "DemoSpec", "demo_run", "render_demo", "run_demo", "yield_with_truth"]


@dataclass(frozen=True)
class DemoSpec:
    """What to render.

    Attributes:
        name: Sequence name.
        frames: Number of frames.
        fps: Frame rate.
        width: Image width.
        height: Image height.
        bunches: Grape bunches along the row.
        seed: Random seed; the same spec always renders the same sequence.
    """

    name: str = "DemoRow"
    frames: int = 150
    fps: float = 15.0
    width: int = 960
    height: int = 540
    bunches: int = 24
    seed: int = 7


def _canopy(rng: np.random.Generator, h: int, w: int) -> NDArray[np.uint8]:
    coarse = rng.normal(0, 1, (h // 32 + 2, w // 32 + 2, 3)).astype(np.float32)
    low = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.normal(0, 1, (h, w, 3)).astype(np.float32), (0, 0), 1.5)
    base = np.array([40, 110, 60], np.float32)  # BGR leaf green
    img = base + 25 * low + 40 * fine
    for _ in range(w // 40):  # canes and wires
        x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
        ang, length = rng.uniform(0, math.pi), rng.uniform(80, 400)
        x1, y1 = x0 + length * math.cos(ang), y0 + length * math.sin(ang)
        cv2.line(img, (int(x0), int(y0)), (int(x1), int(y1)), (30, 60, 90), int(rng.integers(2, 6)))
    out: NDArray[np.uint8] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def _paint_bunches(
    img: NDArray[np.uint8], rng: np.random.Generator, n: int, unit: float, berries: NDArray[np.uint8]
) -> NDArray[np.float64]:
    """Paint ``n`` bunches along the row; mark their berries in ``berries``; return their boxes."""
    h, w = img.shape[:2]
    boxes: list[list[float]] = []
    xs = np.linspace(150, w - 150, n) + rng.uniform(-40, 40, n)
    for x in xs:
        bw, bh = rng.uniform(60, 110) * unit, rng.uniform(90, 170) * unit
        y = rng.uniform(h * 0.2, h * 0.8 - bh)
        colour = np.array([90, 40, 110]) + rng.uniform(-25, 25, 3)
        for _ in range(int(bw * bh / (60 * unit * unit))):  # berries, denser near the top of the bunch
            u, v = rng.uniform(0, 1), rng.uniform(0, 1) ** 1.3
            half = 0.5 * (1.0 - 0.6 * v)
            bx = x + bw * (0.5 + (u - 0.5) * 2 * half)
            by = y + bh * v
            c = tuple(int(k) for k in np.clip(colour + rng.normal(0, 18, 3), 0, 255))
            radius = max(2, int(rng.uniform(5, 9) * unit))
            cv2.circle(img, (int(bx), int(by)), radius, c, -1, cv2.LINE_AA)
            cv2.circle(berries, (int(bx), int(by)), radius, 255, -1)
            cv2.circle(img, (int(bx) - 2, int(by) - 2), 2, (200, 190, 210), -1, cv2.LINE_AA)
        boxes.append([x, y, x + bw, y + bh])
    return np.array(boxes)


def _poses(
    spec: DemoSpec, pano_w: int, pano_h: int, rng: np.random.Generator
) -> list[tuple[float, float, float]]:
    """Camera centre and zoom per frame: out along the row, then back (a U-turn)."""
    poses = []
    zoom = 1.0
    cx, cy = spec.width / 2 + 20.0, pano_h / 2
    speed = _speed(spec)
    v = 0.0
    for k in range(spec.frames):
        target = speed if k < spec.frames * 0.55 else -speed
        v += 0.25 * (target * rng.uniform(0.8, 1.2) - v)  # the walker slows down, turns, speeds up
        zoom += 0.02 * (1.0 + 0.15 * math.sin(k / 17.0) - zoom)
        cx += v
        cy = pano_h / 2 + 0.05 * spec.height * math.sin(k / 11.0) + rng.normal(0, 1)
        half = spec.width / (2 * zoom)
        cx = min(max(cx, half), pano_w - half)
        poses.append((cx + rng.normal(0, 1), cy, zoom))
    return poses


def _speed(spec: DemoSpec) -> float:
    return 0.025 * spec.width  # pixels per frame along the row


def _world_to_image(pose: tuple[float, float, float], spec: DemoSpec) -> NDArray[np.float64]:
    cx, cy, z = pose
    return np.array([[z, 0, spec.width / 2 - z * cx], [0, z, spec.height / 2 - z * cy], [0, 0, 1.0]])


def render_demo(out: Path, spec: DemoSpec | None = None) -> Path:
    """Render the demo sequence into ``out/<name>`` and return that folder.

    An existing complete rendering of the same spec is reused.
    """
    spec = spec or DemoSpec()
    seq = out / spec.name
    done = seq / "seqinfo.ini"
    if (
        done.is_file()
        and (seq / "img1" / f"{spec.frames:06d}.jpg").is_file()
        and (seq / "truth" / "meta.json").is_file()
    ):
        return seq
    rng = np.random.default_rng(spec.seed)
    pano_h = int(spec.height * 1.4)
    pano_w = int(spec.width * 1.3 + _speed(spec) * spec.frames * 0.6)
    pano = _canopy(rng, pano_h, pano_w)
    berries = np.zeros(pano.shape[:2], np.uint8)
    world = _paint_bunches(pano, rng, spec.bunches, spec.height / 540, berries)
    for sub in ("img1", "gt", "det", "camera", "truth"):
        (seq / sub).mkdir(parents=True, exist_ok=True)
    gt_rows: list[str] = []
    det_rows: list[str] = []
    cam_rows: list[str] = []
    prev: NDArray[np.float64] | None = None
    detect_p = rng.uniform(0.6, 0.95, len(world))
    poses = _poses(spec, pano_w, pano_h, rng)
    write_truth(seq, spec, world, berries, poses)
    for k, pose in enumerate(poses, start=1):
        a = _world_to_image(pose, spec)
        frame = cv2.warpAffine(
            pano, a[:2], (spec.width, spec.height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
        )
        cv2.imwrite(str(seq / "img1" / f"{k:06d}.jpg"), frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
        step = np.eye(3) if prev is None else a @ np.linalg.inv(prev)
        prev = a
        cam_rows.append(f"{k}," + ",".join(f"{v:.9g}" for v in step.ravel()))
        boxes = np.concatenate([world[:, :2] * a[0, 0] + a[:2, 2], world[:, 2:] * a[0, 0] + a[:2, 2]], axis=1)
        clipped = np.clip(boxes, 0, [spec.width, spec.height, spec.width, spec.height])
        area = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
        vis = np.prod(np.clip(clipped[:, 2:] - clipped[:, :2], 0, None), axis=1) / area
        for i, (b, v) in enumerate(zip(clipped, vis, strict=True)):
            bw, bh = b[2] - b[0], b[3] - b[1]
            if v < 0.3 or min(bw, bh) < 8:
                continue
            gt_rows.append(f"{k},{i + 1},{b[0]:.2f},{b[1]:.2f},{bw:.2f},{bh:.2f},1,1,{v:.3f}")
            if rng.random() < detect_p[i] * (1.0 if v > 0.6 else 0.6):
                d = b + rng.normal(0, 0.03, 4) * [bw, bh, bw, bh]
                score = rng.beta(7.0, 2.0)
                det_rows.append(
                    f"{k},-1,{d[0]:.2f},{d[1]:.2f},{d[2] - d[0]:.2f},{d[3] - d[1]:.2f},{score:.4f},-1,-1,-1"
                )
        for _ in range(rng.poisson(0.3)):
            w_, h_ = rng.uniform(30, 120), rng.uniform(40, 150)
            x_, y_ = rng.uniform(0, spec.width - w_), rng.uniform(0, spec.height - h_)
            det_rows.append(f"{k},-1,{x_:.2f},{y_:.2f},{w_:.2f},{h_:.2f},{rng.beta(2, 5):.4f},-1,-1,-1")
    (seq / "gt" / "gt.txt").write_text("\n".join(gt_rows) + "\n")
    (seq / "det" / "det.txt").write_text("\n".join(det_rows) + "\n")
    (seq / "camera" / "homographies.txt").write_text("\n".join(cam_rows) + "\n")
    # seqinfo.ini last: its presence marks a complete rendering
    done.write_text(
        "[Sequence]\n"
        f"name={spec.name}\nimDir=img1\nframeRate={spec.fps:g}\nseqLength={spec.frames}\n"
        f"imWidth={spec.width}\nimHeight={spec.height}\nimExt=.jpg\n"
    )
    return seq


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
