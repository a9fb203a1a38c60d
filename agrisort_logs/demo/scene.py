"""The demo's synthetic vineyard row: a textured canopy with grape bunches, and a camera walking along it.

:func:`render_demo` paints the row on a long strip, moves a camera along it (walking, shaking, zooming,
and turning back along the row, so that bunches come into view twice), and writes frames, ground truth,
simulated detections and the true camera motion in the layout that ``agrisort-logs track`` and ``eval``
read.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from agrisort_logs.demo.sensors import write_truth
from agrisort_logs.demo.spec import DemoSpec

__all__ = ["render_demo"]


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
