"""A recording to another recording format: ROS 1 bag <-> ROS 2 MCAP (or bag folder), types and times kept.

Every message keeps its topic, type, log time and content; ROS 1 and ROS 2 bytes are translated by rosbags'
byte-level converters (the ones ``rosbags-convert`` uses), which drop the ROS 1 ``Header.seq`` going to ROS 2
and set it to 0 coming back. Latched ROS 1 topics become ROS 2 topics offered with transient-local
durability, and back. The input is read with the project's readers, so anything ``process`` reads converts
(a bare MCAP file, a bag folder of MCAP or SQLite storage, an unindexed ROS 1 bag, service-event topics),
and written with its writers, whole or not at all.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.convert.converter import LATCH
from rosbags.interfaces import Qos, QosDurability
from rosbags.rosbag2.metadata import dump_qos_v8, parse_qos
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.recording import RawMessage, Recording, TopicInfo, open_recording
from agrisort_logs.write import BagWriter, McapWriter, RecordingWriter, Rosbag2Writer
from converters.errors import ConversionError, RecordingConversionError
from converters.formats import FORMATS, check_out
from converters.rostypes import ROS_ENCODINGS, TopicTypes, TypeResolver

__all__ = ["RecordingConversion", "convert_recording"]

log = logging.getLogger(__name__)

_COMPRESSIONS = {
    "mcap": ("zstd", "lz4", ""),
    "ros2-mcap": ("zstd", ""),
    "ros2-db3": ("zstd", ""),
    "ros1": ("bz2", "lz4", ""),
}


@dataclass(frozen=True)
class RecordingConversion:
    """What a recording conversion wrote.

    Attributes:
        path: The new recording.
        fmt: Its format, one of :data:`converters.formats.FORMATS`.
        source_kind: What the input was (``ros1``, ``mcap``, ``ros2-mcap``, ``ros2-db3``).
        topics: Topics written.
        messages: Messages written.
        skipped: Topics left out, with why (excluded, or an encoding the format cannot hold).
        damage: What could not be read of a damaged input (its readable messages were converted).
    """

    path: Path
    fmt: str
    source_kind: str
    topics: int
    messages: int
    skipped: dict[str, str] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)


class _BagFolderWriter(Rosbag2Writer):
    """A ROS 2 bag folder whose topics carry their QoS profiles."""

    def add_topic(self, info: TopicInfo, store: Typestore, qos: Sequence[Qos], keep: bool) -> int:
        """Register a connection with its offered QoS and the input's definition (``keep``) or ``store``'s."""
        definition = info.definition.decode("utf-8", errors="replace") if keep else None
        digest = (info.metadata.get("topic_type_hash") or store.hash_rihs01(info.msgtype)) if keep else None
        conn = self._writer.add_connection(
            info.topic,
            info.msgtype,
            typestore=store,
            msgdef=definition,
            rihs01=digest,
            offered_qos_profiles=qos,
        )
        self._conns.append(conn)
        return len(self._conns) - 1


def _qos(info: TopicInfo) -> list[Qos]:
    """The QoS profiles a topic was offered with (the ROS 2 latch profile for a latched ROS 1 topic)."""
    if info.encoding == "ros1":
        return list(LATCH) if info.metadata.get("latching") == "1" else []
    text = info.metadata.get("offered_qos_profiles", "")
    try:
        return parse_qos(text) if text.strip() not in ("", "[]") else []
    except Exception:  # an unreadable profile list is dropped, not fatal
        return []


def _latched(info: TopicInfo) -> bool:
    if info.encoding == "ros1":
        return info.metadata.get("latching") == "1"
    return any(q.durability == QosDurability.TRANSIENT_LOCAL for q in _qos(info))


class _Topics:
    """The output topics, each set up when its first message arrives (the definition is chosen then)."""

    def __init__(self, rec: Recording, writer: RecordingWriter, fmt: str, skipped: dict[str, str]) -> None:
        self.rec = rec
        self.writer = writer
        self.dst = "ros1" if fmt == "ros1" else "cdr"
        self.version = 1 if fmt == "ros1" else 2
        self.types = TypeResolver(rec.ros_version)
        self.skipped = skipped
        self.ready: dict[int, tuple[int, TopicTypes | None]] = {}  # input id -> (output id, types)

    def wanted(self, info: TopicInfo) -> bool:
        return info.topic not in self.skipped

    def setup(self, info: TopicInfo, first: bytes | None) -> tuple[int, TopicTypes | None]:
        """Register the output topic of ``info``; its types are None where its bytes are copied as is."""
        if info.encoding not in ROS_ENCODINGS:  # json, protobuf...: an MCAP output keeps it as it is
            assert isinstance(self.writer, McapWriter)
            self.writer.add_input_topic(info, self.types.standard)
            self.ready[info.id] = (info.id, None)
            return self.ready[info.id]

        def check(tt: TopicTypes, data: bytes) -> None:
            out = tt.translate(data, info.encoding, self.dst)
            if out is not data:  # the translated bytes must read back too
                tt.check(out, self.dst)
            else:
                tt.check(data, info.encoding)

        tt = self.types.choose(info, first, check)
        same = info.encoding == self.dst and tt.origin == "recording"
        w = self.writer
        if isinstance(w, _BagFolderWriter):
            out_id = w.add_topic(info, tt.cdr, _qos(info), same and bool(info.definition))
        elif isinstance(w, McapWriter):
            if same:
                w.add_input_topic(info, self.types.standard)
            else:
                text, _ = tt.definition(2)
                qos = _qos(info)
                w.add_input_topic(
                    TopicInfo(
                        id=info.id,
                        topic=info.topic,
                        msgtype=info.msgtype,
                        schema_name=info.msgtype,
                        encoding="cdr",
                        schema_encoding="ros2msg",
                        definition=text.encode(),
                        metadata={"offered_qos_profiles": dump_qos_v8(qos) if qos else ""},
                    ),
                    tt.cdr,
                )
            out_id = info.id
        else:
            assert isinstance(w, BagWriter)
            text, md5 = tt.definition(1)
            meta = {"latching": "1"} if _latched(info) else {}
            if "callerid" in info.metadata:
                meta["callerid"] = info.metadata["callerid"]
            keep = same and info.md5
            w.add_input_topic(
                TopicInfo(
                    id=info.id,
                    topic=info.topic,
                    msgtype=info.msgtype,
                    schema_name=info.schema_name,
                    encoding="ros1",
                    definition=info.definition if keep else text.encode(),
                    md5=info.md5 if keep else md5,
                    metadata=meta,
                ),
                tt.ros1,
            )
            out_id = info.id
        self.ready[info.id] = (out_id, tt)
        return self.ready[info.id]

    def write(self, msg: RawMessage) -> None:
        info = self.rec.topics[msg.topic_id]
        out_id, tt = self.ready.get(msg.topic_id) or self.setup(info, msg.data)
        data = msg.data
        if tt is not None:
            try:
                data = tt.translate(data, info.encoding, self.dst)
            except Exception as err:  # rosbags' converters raise Serde, struct and index errors
                raise RecordingConversionError(
                    f"{self.rec.path}: a message of {info.topic} at {msg.log_time} ns does not fit "
                    f"{info.msgtype} ({' '.join(str(err).split())}); the recording may be damaged"
                ) from err
        w = self.writer
        if isinstance(w, McapWriter | BagWriter):
            w.copy(RawMessage(out_id, msg.log_time, msg.publish_time, msg.sequence, data))
        else:
            w.write(out_id, msg.log_time, data)


def _open_writer(out: Path, fmt: str, rec: Recording, compression: str | None) -> RecordingWriter:
    if fmt == "mcap":
        chunks = rec.chunk_compression
        return McapWriter(
            out, profile="ros2", compression=compression if compression is not None else (chunks or "zstd")
        )
    if fmt == "ros1":
        return BagWriter(out, compression=compression or "", callerid=None)
    return _BagFolderWriter(
        out, storage="mcap" if fmt == "ros2-mcap" else "sqlite3", compression=compression or ""
    )


def _check(src: Path, out: Path, fmt: str, compression: str | None) -> None:
    if fmt not in FORMATS:
        raise ConversionError(f"unknown recording format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if compression is not None and compression not in _COMPRESSIONS[fmt]:
        raise ConversionError(
            f"compression {compression!r} is not available for {fmt}; choose one of "
            f"{', '.join(c or 'none' for c in _COMPRESSIONS[fmt])}"
        )
    s, o = src.resolve(), out.resolve()
    if s == o or s in o.parents:
        raise ConversionError(
            f"{out}: is the input recording or inside it; write the new recording elsewhere"
        )
    check_out(out, fmt)


def convert_recording(
    src: Path,
    out: Path,
    fmt: str = "mcap",
    *,
    compression: str | None = None,
    exclude_topics: Sequence[str] = (),
) -> RecordingConversion:
    """Convert a recording to another format, keeping every topic's type and every message's log time.

    ROS 1 -> ROS 2 translates each message to CDR (``Header.seq`` is dropped, as ROS 2 has none); ROS 2 ->
    ROS 1 translates to ROS 1 serialisation (``seq`` is 0). Between two formats of the same ROS version the
    bytes are copied. A topic of another encoding (JSON, protobuf) is copied into an MCAP output and left out
    of a bag. MCAP metadata and attachments are copied where both ends are MCAP.

    Args:
        src: The recording: an MCAP file, a ROS 2 bag folder (MCAP or SQLite), a .db3 file or a ROS 1 bag.
        out: The new recording: a file for ``mcap`` and ``ros1``, a folder for ``ros2-mcap`` and ``ros2-db3``
            (a recording of that kind already there is replaced; the input is never changed).
        fmt: One of :data:`converters.formats.FORMATS`.
        compression: Chunk compression (``zstd``, ``lz4``, or "" for none) for mcap (default: the input's,
            else zstd); ``zstd`` for ros2 bags; ``bz2`` or ``lz4`` for ros1 (default: none).
        exclude_topics: Topics to leave out.

    Returns:
        What was written.

    Raises:
        RecordingError: The input cannot be read.
        RecordingConversionError: A topic's type has no usable definition, or a message does not fit it.
        ConversionError: A bad format or compression, or ``out`` is the input or holds something else.
        OutputError: The new recording cannot be written.
    """
    src, out = Path(src), Path(out)
    _check(src, out, fmt, compression)
    skipped: dict[str, str] = {t: "excluded" for t in exclude_topics}
    with open_recording(src) as rec:
        writer = _open_writer(out, fmt, rec, compression)
        topics = _Topics(rec, writer, fmt, skipped)
        ids: set[int] = set()
        for info in rec.topics.values():
            if not topics.wanted(info):
                continue
            if fmt != "mcap" and info.encoding not in ROS_ENCODINGS:
                skipped[info.topic] = f"{info.encoding} messages cannot go into a {fmt} recording"
                continue
            if fmt == "ros1" and "/msg/" not in info.msgtype:
                skipped[info.topic] = f"ROS 1 has no {info.msgtype} topics (a ROS 2 service event)"
                continue
            ids.add(info.id)
        try:
            if isinstance(writer, McapWriter) and rec.kind in ("mcap", "ros2-mcap"):
                for name, data in rec.metadata():
                    writer.add_metadata(name, data)
                for att in rec.attachments():
                    writer.add_attachment(att)
            count = 0
            for msg in rec.messages(ids):
                topics.write(msg)
                count += 1
            for tid in sorted(ids - set(topics.ready)):
                topics.setup(rec.topics[tid], None)  # a topic without messages is kept
            writer.commit()
        except BaseException as err:
            writer.abort()
            if isinstance(err, AgrisortLogsError):
                raise
            if isinstance(err, Exception):
                raise RecordingConversionError(
                    f"{src}: cannot convert to {fmt} ({type(err).__name__}: {' '.join(str(err).split())})"
                ) from err
            raise
        damage = [d.reason for d in rec.damage]
    for topic, why in skipped.items():
        if why != "excluded":
            log.warning("%s: topic %s left out: %s", src, topic, why)
    for reason in damage:
        log.warning("%s: part of the recording could not be read (%s); the rest was converted", src, reason)
    return RecordingConversion(out, fmt, rec.kind, len(ids), count, skipped, damage)
