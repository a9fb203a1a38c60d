"""Detector benchmark: ``YoloDetector.detect`` frames per second on 1280x720 frames, batch 1 against 8.

    python benchmarks/detector.py [--model PATH ...] [--frames N] [--batches 1,8] [--device cpu|cuda]
                                  [--repeat R] [--no-dynamic] [--json FILE]

By default it times the real model in ../shared/models (a YOLOv8n-seg, 640x640 input) as TorchScript and
as ONNX. Both files were exported with batch 1; the TorchScript trace runs any batch (the detector checks
that at load), the ONNX file's input is fixed at batch 1, so its "batch 8" runs frame by frame. To time
ONNX batches too, the TorchScript model is exported again to ONNX with a dynamic batch dimension (into a
temporary folder; needs the ``onnx`` package; ``--no-dynamic`` skips it).

Each case is timed end to end as ``detect`` does it (letterbox, model, decoding, NMS) on N frames (the
32 px apple control scaled to 1280x720, so that every frame has detections), after two warm-up calls
(TorchScript's profiling executor optimises on its first calls), best of R runs. Prints one markdown
table, and with ``--json`` writes the rows to a file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agrisort_logs.detect.yolo import YoloDetector, load_detector  # noqa: E402

SHARED_MODELS = ROOT.parent / "shared" / "models"
DEFAULT_MODELS = [SHARED_MODELS / "yolov8n-seg-apple.torchscript", SHARED_MODELS / "yolov8n-seg-apple.onnx"]


def frames(n: int) -> list[np.ndarray]:
    """N different 1280x720 BGR frames: the 32 px apple control, scaled and shifted a little each time."""
    control = cv2.imread(str(SHARED_MODELS / "images" / "apples_9x32px.png"))
    rng = np.random.default_rng(0)
    if control is None:  # no shared folder: noise (fewer detections, the same model time)
        return [rng.integers(0, 256, (720, 1280, 3), dtype=np.uint8) for _ in range(n)]
    big = cv2.resize(control, (1280, 1280), interpolation=cv2.INTER_LINEAR)
    return [np.ascontiguousarray(big[k * 8 % 560 : k * 8 % 560 + 720]) for k in range(n)]


def dynamic_onnx(torchscript: Path, onnx_like: Path, folder: Path) -> Path | None:
    """The TorchScript model exported to ONNX with a dynamic batch, with the ONNX file's metadata."""
    try:
        import onnx
        import torch
    except ImportError:
        return None
    out = folder / "yolov8n-seg-apple.dynamic-batch.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        module = torch.jit.load(str(torchscript), map_location="cpu")
        names = ["output0", "output1"]
        torch.onnx.export(
            module,
            (torch.zeros(1, 3, 640, 640),),
            str(out),
            dynamo=False,
            opset_version=17,
            input_names=["images"],
            output_names=names,
            dynamic_axes={"images": {0: "batch"}, **{n: {0: "batch"} for n in names}},
        )
    model = onnx.load(str(out))
    if onnx_like.is_file():
        for prop in onnx.load(str(onnx_like), load_external_data=False).metadata_props:
            entry = model.metadata_props.add()
            entry.key = prop.key
            entry.value = prop.value.replace("'dynamic': False", "'dynamic': True")
    onnx.save(model, str(out))
    return out


def time_case(det: YoloDetector, batch: int, images: list[np.ndarray], repeat: int) -> dict[str, Any]:
    for _ in range(2):
        det.detect(images[:batch])
    best = float("inf")
    found = 0
    for _ in range(repeat):
        start = time.perf_counter()
        found = 0
        for i in range(0, len(images), batch):
            found += sum(len(d.scores) for d in det.detect(images[i : i + batch]))
        best = min(best, time.perf_counter() - start)
    if det.fixed_batch is None or det.fixed_batch == batch:
        runs = f"{batch} frame{'s' if batch > 1 else ''} a model call"
    else:
        runs = f"model fixed at batch {det.fixed_batch}: {det.fixed_batch} a call"
    return {
        "model": det.path.name,
        "runtime": f"{det.backend.runtime} ({det.backend.device})",
        "batch": batch,
        "runs": runs,
        "frames": len(images),
        "seconds": best,
        "fps": len(images) / best,
        "detections": found,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, action="append", help="a model file (repeatable); default: shared")
    ap.add_argument("--frames", type=int, default=32, help="frames per run (default 32)")
    ap.add_argument("--batches", default="1,8", help="batch sizes, comma-separated (default 1,8)")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per case, the best is kept (default 2)")
    ap.add_argument("--no-dynamic", action="store_true", help="do not time a dynamic-batch ONNX export")
    ap.add_argument("--json", type=Path, help="write the rows to this file")
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    images = frames(args.frames)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        models = list(args.model or [m for m in DEFAULT_MODELS if m.is_file()])
        if not models:
            print(f"no model: pass --model PATH ({SHARED_MODELS} is absent)", file=sys.stderr)
            return 2
        if args.model is None and not args.no_dynamic:
            extra = dynamic_onnx(DEFAULT_MODELS[0], DEFAULT_MODELS[1], Path(tmp))
            if extra is not None:
                models.append(extra)
        for path in models:
            det = load_detector(path, device=args.device)
            print(f"- {det.describe()}", file=sys.stderr)
            for batch in batches:
                rows.append(time_case(det, batch, images, args.repeat))
    cpu = f"{platform.machine()}, {os.cpu_count()} CPUs"
    head = f"{args.frames} per run, best of {args.repeat}; {cpu}; device {args.device}"
    print(f"Detector: 1280x720 frames, {head}\n")
    print("| model | runtime (device) | batch | how it runs | frames/s | vs batch 1 | detections |")
    print("| --- | --- | ---: | --- | ---: | ---: | ---: |")
    base: dict[str, float] = {}
    for r in rows:
        base.setdefault(r["model"], r["fps"])
        ratio = r["fps"] / base[r["model"]]
        print(
            f"| {r['model']} | {r['runtime']} | {r['batch']} | {r['runs']} | {r['fps']:.2f} | "
            f"{ratio:.2f}x | {r['detections']} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
