"""A folder of images (with optional detections) to a MOT-format sequence."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2

from converters.errors import ConversionError

__all__ = ["IMAGE_SUFFIXES", "images_to_mot"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def images_to_mot(
    images: Path,
    out: Path,
    fps: float,
    *,
    detections: Path | None = None,
    name: str | None = None,
    link: bool = True,
) -> Path:
    """Lay out the images of a folder, in name order, as a MOT sequence that ``track`` reads.

    Args:
        images: Folder of .jpg/.jpeg/.png frames; their sorted names give the frame order.
        out: Parent folder; the sequence is written to ``out/<name>``.
        fps: The frame rate of the recording.
        detections: A MOT det.txt for these frames (1-based, in the same order), copied to det/.
        name: Sequence name (default: the images folder's name).
        link: Symlink the frames instead of copying them (the input is never modified).

    Returns:
        The sequence folder.

    Raises:
        ConversionError: No images, mixed extensions, an unreadable first image, or a bad fps.
    """
    if fps <= 0:
        raise ConversionError(f"fps must be positive, got {fps}")
    files = (
        sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if images.is_dir() else []
    )
    if not files:
        raise ConversionError(f"{images}: no .jpg/.jpeg/.png images found")
    suffixes = {p.suffix.lower() for p in files}
    if len(suffixes) > 1:
        raise ConversionError(
            f"{images}: mixed image types {sorted(suffixes)}; convert them to one type first"
        )
    first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise ConversionError(f"{files[0]}: cannot decode the first image")
    seq = out / (name or images.name)
    img1 = seq / "img1"
    img1.mkdir(parents=True, exist_ok=True)
    ext = files[0].suffix.lower()
    for k, src in enumerate(files, start=1):
        dst = img1 / f"{k:06d}{ext}"
        if dst.exists() or dst.is_symlink():
            dst.unlink()
        if link:
            os.symlink(src.resolve(), dst)
        else:
            shutil.copyfile(src, dst)
    if detections is not None:
        if not detections.is_file():
            raise ConversionError(f"{detections}: detection file not found")
        (seq / "det").mkdir(exist_ok=True)
        shutil.copyfile(detections, seq / "det" / "det.txt")
    (seq / "seqinfo.ini").write_text(
        "[Sequence]\n"
        f"name={seq.name}\nimDir=img1\nframeRate={fps:g}\nseqLength={len(files)}\n"
        f"imWidth={first.shape[1]}\nimHeight={first.shape[0]}\nimExt={ext}\n"
    )
    return seq
