"""``convert SRC OUT``: what SRC is and what OUT should be, told from their paths, and the converter run.

* a recording (.bag, .mcap, .db3, a ROS 2 bag folder) -> .mcap, .bag or a folder (a ROS 2 bag; ``to``
  ``ros2-db3`` for SQLite storage): :func:`converters.bags.convert_recording`;
* a video (.mp4, .mov, .mkv, .avi, .m4v, .webm), a folder of images or a MOT sequence (seqinfo.ini, img1/,
  det/det.txt) -> .mcap, .bag or a folder: :func:`converters.footage.video_to_recording`,
  :func:`converters.footage.images_to_recording`, :func:`converters.recording.sequence_to_recording`;
* a processed folder, an annotated recording or a tracks.parquet -> MOT results (.txt):
  :func:`converters.tables.tracks_to_mot`, :func:`converters.annotated.annotated_to_mot`;
* a CVAT "MOT 1.1" export (.zip, or its folder) -> a folder of MOT ground truth:
  :func:`converters.cvat.cvat_to_mot`;
* a processed folder (or a recording with ``tracks``) -> .mp4 of the tracks drawn, and a PNG of one frame:
  :func:`converters.render.render_tracks`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

from converters.annotated import ANNOTATED_NAMES, annotated_to_mot
from converters.bags import convert_recording
from converters.cvat import cvat_to_mot, is_cvat_export
from converters.errors import ConversionError, InputKindError
from converters.footage import VIDEO_SUFFIXES, images_to_recording, video_to_recording
from converters.formats import FORMATS
from converters.images import IMAGE_SUFFIXES
from converters.recording import sequence_to_recording
from converters.render import render_tracks
from converters.tables import tracks_to_mot

__all__ = ["SOURCES", "TARGETS", "ConvertOptions", "ConvertResult", "convert", "plan", "source_kind"]

TARGETS = (*FORMATS, "mot", "mot-gt", "mp4")
"""What a conversion makes: a recording format, MOT results, MOT ground truth, or an MP4 of the tracks."""

SOURCES = ("recording", "video", "images", "mot-sequence", "processed", "tracks-table", "cvat")
"""What an input can be."""

_NAMES = {
    "recording": "recording",
    "video": "video",
    "images": "folder of images",
    "mot-sequence": "MOT sequence",
    "processed": "processed folder",
    "tracks-table": "tracks table",
    "cvat": "CVAT export",
}
_MAKES = {
    "recording": (*FORMATS, "mot", "mp4"),
    "video": FORMATS,
    "images": FORMATS,
    "mot-sequence": FORMATS,
    "processed": ("mot", "mp4"),
    "tracks-table": ("mot",),
    "cvat": ("mot-gt",),
}


@dataclass(frozen=True)
class ConvertOptions:
    """The options of the conversions (each converter uses those that concern it).

    Attributes:
        fps: Frame rate of an image folder's stamps (default 10), or of the MP4 (default: the camera's).
        image: Image kind written for footage (jpeg, png, or a raw encoding; default: jpeg, png for PNGs).
        detections: A MOT det.txt for a video's or image folder's frames (frame 1 = the first).
        image_topic: The image topic to write (footage), or the camera to read (tracks, MP4).
        compression: A recording's compression.
        exclude_topics: Topics to leave out of a recording conversion.
        max_frames: Only the first frames of a video.
        tracks: A tracks.parquet to draw on the recording's frames (MP4).
        width: Scale the MP4 or PNG to this width.
        frame: The frame index (0-based) saved as ``png``.
        png: The PNG path of that frame.
        label: The one CVAT label to keep.
    """

    fps: float | None = None
    image: str | None = None
    detections: Path | None = None
    image_topic: str | None = None
    compression: str | None = None
    exclude_topics: tuple[str, ...] = ()
    max_frames: int | None = None
    tracks: Path | None = None
    width: int | None = None
    frame: int | None = None
    png: Path | None = None
    label: str | None = None


@dataclass(frozen=True)
class ConvertResult:
    """What a conversion did.

    Attributes:
        source: What SRC was, one of :data:`SOURCES`.
        target: What was made, one of :data:`TARGETS`.
        output: The main output (None for a PNG alone).
        details: The converter's own description of what it wrote, as plain values (for JSON).
    """

    source: str
    target: str
    output: Path | None
    details: dict[str, Any] = field(default_factory=dict)


def _has_images(folder: Path) -> bool:
    return any(p.suffix.lower() in IMAGE_SUFFIXES for p in folder.iterdir() if p.is_file())


def source_kind(src: Path) -> str:
    """What ``src`` is, one of :data:`SOURCES`, told from its name and the files in it.

    Raises:
        InputKindError: Nothing is there, or it is none of these.
    """
    if not src.exists():
        raise InputKindError(f"{src}: no such file or folder")
    if src.is_file():
        suffix = src.suffix.lower()
        if suffix in VIDEO_SUFFIXES:
            return "video"
        if suffix == ".zip":
            return "cvat"
        if suffix == ".parquet":
            return "tracks-table"
        return "recording"
    if (src / "seqinfo.ini").is_file():
        return "mot-sequence"
    if is_cvat_export(src):
        return "cvat"
    if any((src / n).is_file() for n in (*ANNOTATED_NAMES, "tracks.parquet")):
        return "processed"
    if (src / "metadata.yaml").is_file() or any(src.glob("*.mcap")) or any(src.glob("*.db3")):
        return "recording"
    try:
        if _has_images(src):
            return "images"
    except OSError as err:
        raise InputKindError(f"{src}: cannot list the folder ({err.strerror})") from err
    raise InputKindError(
        f"{src}: not a recording, a video, a folder of images, a MOT sequence, a processed folder or a CVAT "
        "export; see agrisort-logs convert --help"
    )


def _target(source: str, out: Path | None, png: Path | None) -> str:
    if out is None:
        if png is not None:
            return "mp4"
        raise InputKindError("give OUT (or --png with --frame for one picture)")
    suffix = out.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return "mp4"
    named = {".txt": "mot", ".mcap": "mcap", ".bag": "ros1"}
    if suffix in named:
        return named[suffix]
    if suffix == ".db3":
        raise InputKindError(f"{out}: a ROS 2 SQLite bag is a folder; give a folder name with --to ros2-db3")
    if source == "cvat":
        return "mot-gt"
    if source in ("processed", "tracks-table"):
        raise InputKindError(f"{out}: give OUT a .txt name (MOT results, <sequence>.txt) or .mp4 (a video)")
    return "ros2-mcap"


def plan(src: Path, out: Path | None, to: str | None = None, png: Path | None = None) -> tuple[str, str]:
    """What ``src`` is and what the conversion makes of it.

    Args:
        src: The input.
        out: The output path (None for a PNG alone).
        to: What to make (one of :data:`TARGETS`); default: told from ``out``'s name.
        png: A PNG path (``out`` may then be None).

    Returns:
        (source kind, target).

    Raises:
        InputKindError: ``src`` is of no known kind, ``out`` says nothing, or the pair is not supported.
    """
    source = source_kind(src)
    if to is not None and to not in TARGETS:
        raise InputKindError(f"unknown target {to!r}; choose one of {', '.join(TARGETS)}")
    target = to or _target(source, out, png)
    if target not in _MAKES[source]:
        makes = ", ".join(_MAKES[source])
        raise InputKindError(
            f"{src}: a {_NAMES[source]} converts to {makes}, not to {target}; name OUT accordingly"
        )
    if target != "mp4" and out is None:
        raise InputKindError(f"give OUT: where the {target} output goes")
    return source, target


def _plain(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return {k: _plain(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _check(source: str, target: str, o: ConvertOptions) -> None:
    """Refuse options that do not concern this conversion, rather than ignore them."""
    footage = source in ("video", "images", "mot-sequence")
    used = (
        ("fps", "--fps", source == "images" or target in ("mp4", "mot-gt")),
        ("image", "--image", footage),
        ("detections", "--detections", source in ("video", "images")),
        ("compression", "--compression", target in FORMATS),
        ("exclude_topics", "--exclude-topic", source == "recording" and target in FORMATS),
        ("max_frames", "--max-frames", source in ("video", "mot-sequence")),
        ("image_topic", "--image-topic", footage or target in ("mot", "mp4")),
        ("tracks", "--tracks", target == "mp4"),
        ("width", "--width", target == "mp4"),
        ("frame", "--frame", target == "mp4"),
        ("png", "--png", target == "mp4"),
        ("label", "--label", target == "mot-gt"),
    )
    default = ConvertOptions()
    for name, flag, ok in used:
        if not ok and getattr(o, name) != getattr(default, name):
            raise ConversionError(f"{flag} does not apply to converting a {_NAMES[source]} to {target}")


def convert(
    src: Path, out: Path | None, *, to: str | None = None, options: ConvertOptions | None = None
) -> ConvertResult:
    """Convert ``src`` into ``out``, the kind of each told from its path (or ``to``).

    Args:
        src: The input (see the table in this module's documentation); it is only read.
        out: The output: written whole or not at all (None for a PNG alone).
        to: What to make, one of :data:`TARGETS` (default: from ``out``'s name).
        options: The conversion's options.

    Returns:
        What was done.

    Raises:
        InputKindError: What ``src`` is, or what to make of it, cannot be told, or the pair is not supported.
        ConversionError: An option that does not apply, or the converter's own errors.
        AgrisortLogsError: The errors of the readers and writers (a recording that cannot be read...).
    """
    src = Path(src)
    o = options or ConvertOptions()
    source, target = plan(src, out, to, o.png)
    _check(source, target, o)
    if target == "mp4":
        info: Any = render_tracks(
            src,
            out,
            tracks=o.tracks,
            image_topic=o.image_topic,
            fps=o.fps,
            width=o.width,
            frame=o.frame,
            png=o.png,
        )
    elif target == "mot-gt":
        assert out is not None
        info = cvat_to_mot(src, out, label=o.label, fps=o.fps or 30.0)
    elif target == "mot":
        assert out is not None
        info = {"rows": _to_mot(source, src, out, o.image_topic)}
    else:
        assert out is not None
        info = _to_recording(source, src, out, target, o)
    return ConvertResult(source, target, out, _plain(info))


def _to_mot(source: str, src: Path, out: Path, image_topic: str | None) -> int:
    if source == "tracks-table":
        return tracks_to_mot(src, out, image_topic)
    if source == "processed" and (src / "tracks.parquet").is_file():
        return tracks_to_mot(src / "tracks.parquet", out, image_topic)  # the table has the backfilled boxes
    return annotated_to_mot(src, out, image_topic)


def _to_recording(source: str, src: Path, out: Path, fmt: str, o: ConvertOptions) -> Any:
    if source == "recording":
        return convert_recording(src, out, fmt, compression=o.compression, exclude_topics=o.exclude_topics)
    common: dict[str, Any] = {"fmt": fmt, "image_topic": o.image_topic, "compression": o.compression or None}
    if source == "video":
        return video_to_recording(
            src, out, image=o.image or "jpeg", detections=o.detections, max_frames=o.max_frames, **common
        )
    if source == "images":
        return images_to_recording(
            src, out, fps=o.fps or 10.0, image=o.image, detections=o.detections, **common
        )
    has_det = (src / "det" / "det.txt").is_file()
    return sequence_to_recording(
        src,
        out,
        image=o.image or "jpeg",
        detections_topic="/camera/detections" if has_det else None,
        max_frames=o.max_frames,
        **common,
    )
