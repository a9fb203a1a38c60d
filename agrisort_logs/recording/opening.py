"""Finding out what a path holds and opening it with the right reader."""

from __future__ import annotations

import re
from pathlib import Path

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from agrisort_logs.errors import RecordingError
from agrisort_logs.recording.mcap.recording import McapRecording
from agrisort_logs.recording.mcap.records import MAGIC
from agrisort_logs.recording.model import Damage, Recording
from agrisort_logs.recording.ros1bag import Ros1BagRecording
from agrisort_logs.recording.ros1scan import Ros1ScanRecording
from agrisort_logs.recording.sqlite import Db3Recording

__all__ = ["natural_key", "open_recording", "recording_stem"]

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _magic(path: Path) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(16)
    except OSError as err:
        raise RecordingError(f"{path}: cannot open ({err.strerror}); check the path and permissions") from err


_METADATA_HINT = "rebuild it with `ros2 bag reindex` on a copy of the bag"


def _yaml_problem(err: YAMLError) -> str:
    """What is wrong with a YAML text, on one line."""
    problem = getattr(err, "problem", None)
    mark = getattr(err, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}"
    return " ".join(str(err).split())


def natural_key(path: Path) -> list[int | str]:
    """Sort key that puts file names in natural order: ``rec_2.mcap`` before ``rec_10.mcap``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _bag_metadata(folder: Path) -> tuple[list[str], str]:
    """What a ROS 2 bag folder's metadata.yaml says about its storage.

    Returns:
        The storage files it lists, in order (empty when it lists none), and the per-message compression
        format it declares (``""`` for none); ``([], "")`` when the folder has no metadata.yaml.

    Raises:
        RecordingError: metadata.yaml cannot be read, is not YAML, or is not rosbag2 metadata (no
            ``rosbag2_bagfile_information.relative_file_paths`` list).
    """
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return [], ""
    try:
        text = meta.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise RecordingError(f"{meta}: cannot open ({err.strerror}); check the path and permissions") from err
    try:
        doc = YAML(typ="safe").load(text)
    except YAMLError as err:
        raise RecordingError(f"{meta}: not valid YAML ({_yaml_problem(err)}); {_METADATA_HINT}") from err
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    paths = info.get("relative_file_paths") if isinstance(info, dict) else None
    if not isinstance(info, dict) or not isinstance(paths, list):
        raise RecordingError(
            f"{meta}: not rosbag2 metadata (no rosbag2_bagfile_information.relative_file_paths list); "
            + _METADATA_HINT
        )
    mode = str(info.get("compression_mode") or "").lower()
    fmt = str(info.get("compression_format") or "").lower()
    return [str(name) for name in paths if name is not None], (fmt if mode == "message" else "")


def open_recording(path: str | Path) -> Recording:
    """Open an MCAP file, a ROS 2 bag folder (MCAP or SQLite storage), a ``.db3`` file or a ROS 1 bag.

    Args:
        path: The recording.

    Returns:
        The open recording (use it as a context manager).

    Raises:
        RecordingError: Nothing is there, or it is not a recording this tool reads.
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder; give an .mcap file, a ROS 2 bag folder or a .bag")
    if p.is_dir():
        names, compression = _bag_metadata(p)
        listed = [p / name for name in names]
        files = [f for f in listed if f.is_file()]
        missing = [f for f in listed if not f.is_file()] if files else []
        if not files:  # no metadata.yaml (a recorder that crashed writes none), or none of its files
            files = sorted(p.glob("*.mcap"), key=natural_key) + sorted(p.glob("*.db3"), key=natural_key)
        if any(f.suffix not in (".mcap", ".db3") for f in files):
            raise RecordingError(
                f"{p}: storage file {files[0].name} is compressed or of an unknown kind; "
                "decompress the bag (ros2 bag convert) and retry"
            )
        if compression not in ("", "zstd"):
            raise RecordingError(
                f"{p}: messages compressed with {compression!r}; decompress the bag and retry"
            )
        rec: Recording | None = None
        if files and all(f.suffix == ".db3" for f in files):
            rec = Db3Recording(p, files)
        mcaps = [f for f in files if f.suffix == ".mcap"]
        if rec is None and mcaps:
            rec = McapRecording(p, mcaps, kind="ros2-mcap")
        if rec is not None:
            rec.message_compression = compression
            rec.damage += [
                Damage(-1, f"{f.name}: listed in metadata.yaml but missing; its messages are lost", False)
                for f in missing
            ]
            return rec
        if listed:
            raise RecordingError(
                f"{p}: metadata.yaml lists {listed[0].name}, which is missing; the bag is incomplete"
            )
        raise RecordingError(f"{p}: folder has no .mcap or .db3 file; give a ROS 2 bag folder")
    head = _magic(p)
    if head.startswith(MAGIC):
        return McapRecording(p)
    if head.startswith(_ROS1_MAGIC[:9]):
        try:
            return Ros1BagRecording(p)
        except RecordingError as err:
            cause = str(err.__cause__ or err)
            if not head.startswith(_ROS1_MAGIC) or any(
                w in cause for w in ("version", "encryption", "magic")
            ):
                raise
            # no index (cut off mid-write) or a damaged one: read the records from start to end
            return Ros1ScanRecording(p, cause)
    if head.startswith(_SQLITE_MAGIC):
        return Db3Recording(p, [p])
    raise RecordingError(
        f"{p}: not a recording this tool reads (no MCAP, ROS 1 bag or SQLite magic); "
        "give an .mcap file, a ROS 2 bag folder or a .bag"
    )


def recording_stem(path: str | Path) -> str:
    """The name a recording's outputs are filed under: the file's stem or the bag folder's name."""
    p = Path(path)
    return p.name if p.is_dir() else p.stem
