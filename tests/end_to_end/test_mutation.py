"""Property-based robustness test: real recordings, truncated and mutated, read with open_recording.

Each example takes one recording, applies one mutation (truncation at an offset; bytes flipped in the
header, a chunk, message data, the summary/index, or anywhere; a record cut short, the rest of the file
following it) and reads everything: topics, time range, all messages, attachments, metadata. Reading must

* succeed, with every message it yields (log_time, data) one of the original file's messages (a multiset
  subset; the originals come from the same reader on the unmutated file), and with messages lost only
  where the recording says it is damaged (``truncated``); or
* raise an :class:`AgrisortLogsError` whose message is one line naming the recording;

never raise anything else, never hang (10 s limit per read), never change the input (no byte changed,
no file added beside it).

The multiset-subset check only holds where the damage can be noticed: truncation anywhere, the MCAP
header, and everything in an MCAP file whose chunks and summary carry CRCs. A flipped byte in message data
that no CRC covers (a ROS 1 bag, a SQLite bag, an MCAP written without CRCs) is undetectable by design;
such examples are only checked for the error contract.

The count of mutated files tried and the outcome split is printed at the end of the module (``-s``) and
written to ``mutation_stats.json`` in pytest's base temporary folder.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import struct
import tempfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from recordings import OUTPUT_FILES

from agrisort_logs.demo import DemoSpec, render_demo
from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import open_recording
from converters.recording import sequence_to_recording

pytestmark = pytest.mark.slow  # property tests over mutated recordings

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
RECORDINGS = SHARED / "recordings"

READ_LIMIT_S = 10.0
EXAMPLES_PER_SOURCE = 150
MCAP_MAGIC = b"\x89MCAP0\r\n"

STATS: Counter[str] = Counter()
SILENT: list[str] = []

# Library bugs the property found, each reproduced by a strict xfail test at the end of this module. While a
# bug is listed here the property counts (and prints) the examples that hit it instead of failing on them;
# when its xfail test starts to pass (XPASS fails the run), remove it here so that the property checks it.
KNOWN_BUGS: set[str] = set()  # fixed: silent_loss, attachment_crc, multiline_error (regression tests below)


def known_bug(bug: str, example: str) -> bool:
    """True (and the example counted) when ``bug`` is a known one; False when the caller should fail."""
    if bug not in KNOWN_BUGS:
        return False
    STATS[bug] += 1
    SILENT.append(f"{bug}: {example}")
    return True


# -- time limit ----------------------------------------------------------------------------------------------
class _Hang(BaseException):
    """Raised by the alarm; a BaseException so that no ``except Exception`` in library code swallows it."""


@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise _Hang(f"reading took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# -- reading everything --------------------------------------------------------------------------------------
@dataclass
class ReadResult:
    messages: Counter[tuple[int, bytes]]
    attachments: Counter[tuple[str, bytes]]
    truncated: bool
    damage: list[str]


def read_all(path: Path) -> ReadResult:
    """Everything a caller can read from a recording, through open_recording."""
    with open_recording(path) as rec:
        topics = rec.topics
        for info in topics.values():
            assert isinstance(info.topic, str)
        _ = rec.time_range  # a property that reads the file (db3) or the summary
        msgs: Counter[tuple[int, bytes]] = Counter()
        for m in rec.messages():
            assert m.topic_id in topics, f"message on unknown topic id {m.topic_id}"
            msgs[(m.log_time, bytes(m.data))] += 1
        atts = Counter((a.name, bytes(a.data)) for a in rec.attachments())
        for name, meta in rec.metadata():
            assert isinstance(name, str)
            assert all(isinstance(k, str) and isinstance(v, str) for k, v in meta.items())
        return ReadResult(msgs, atts, rec.truncated, [d.reason for d in rec.damage])


# -- the recordings ------------------------------------------------------------------------------------------
Region = tuple[int, int]  # [start, end) byte range in the mutated file


class Source:
    """One original recording, with the byte regions that the mutations aim at.

    A plain class (not a dataclass), so that hypothesis reports a failing example with the short repr.

    Attributes:
        name: Test id.
        root: The recording as opened (a file, or a bag folder holding ``target``).
        target: The file that is mutated (``root`` itself, or the storage file in the bag folder).
        fmt: ``mcap``, ``ros1`` or ``db3``.
        protected: True when every chunk and the summary carry CRCs (so every flip is detectable).
        regions: Mutation kind -> byte regions it may hit.
        records: Top-level records (start, end), for cutting one short.
        original: What the unmutated recording reads as.
    """

    def __init__(self, name: str, root: Path, target: Path, fmt: str) -> None:
        self.name = name
        self.root = root
        self.target = target
        self.fmt = fmt
        self.protected = False
        self.regions: dict[str, list[Region]] = {}
        self.records: list[Region] = []
        self.original: ReadResult | None = None

    def __repr__(self) -> str:
        return f"Source({self.name})"

    @property
    def kinds(self) -> list[str]:
        return ["truncate", *(k for k, v in self.regions.items() if v), *(["cut"] if self.records else [])]


def _mcap_layout(path: Path) -> tuple[dict[str, list[Region]], list[Region], bool]:
    data = path.read_bytes()
    (hlen,) = struct.unpack_from("<Q", data, 9)
    data_start = 8 + 9 + hlen
    records: list[Region] = []
    crcs: list[int] = []
    pos = 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        records.append((pos, pos + 9 + length))
        if opcode == 0x06:  # chunk: start, end, uncompressed size, uncompressed crc
            crcs.append(struct.unpack_from("<I", data, pos + 9 + 24)[0])
        if opcode == 0x02:  # footer
            break
        pos += 9 + length
    _op, _len, summary_start, _offsets, summary_crc = struct.unpack_from("<BQQQI", data, len(data) - 8 - 29)
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in summary.chunk_indexes]
    regions = {
        "header": [(0, data_start)],
        "chunk": chunks,
        "summary": [(summary_start, len(data))],
        "anywhere": [(0, len(data))],
    }
    protected = bool(crcs) and all(crcs) and summary_crc != 0
    return regions, [r for r in records if r[1] - r[0] > 9], protected


def _ros1_layout(path: Path) -> tuple[dict[str, list[Region]], list[Region]]:
    data = path.read_bytes()
    magic = len(b"#ROSBAG V2.0\n")

    def record(pos: int) -> tuple[dict[bytes, bytes], int]:
        (hlen,) = struct.unpack_from("<I", data, pos)
        fields: dict[bytes, bytes] = {}
        p = pos + 4
        while p < pos + 4 + hlen:
            (flen,) = struct.unpack_from("<I", data, p)
            name, _, value = data[p + 4 : p + 4 + flen].partition(b"=")
            fields[name] = value
            p += 4 + flen
        (dlen,) = struct.unpack_from("<I", data, p)
        return fields, p + 4 + dlen

    bag_header, first = record(magic)
    (index_pos,) = struct.unpack("<Q", bag_header[b"index_pos"])
    records: list[Region] = []
    pos = magic
    while pos < len(data):
        _fields, end = record(pos)
        records.append((pos, end))
        pos = end
    regions = {
        "header": [(0, first)],
        "chunk": [(first, index_pos)],
        "summary": [(index_pos, len(data))],
        "anywhere": [(0, len(data))],
    }
    return regions, records


def _message_regions(path: Path, original: ReadResult) -> list[Region]:
    """Where the original messages' bytes lie verbatim in the file (uncompressed storage only)."""
    data = path.read_bytes()
    out: list[Region] = []
    for _t, payload in original.messages:
        at = data.find(payload) if len(payload) >= 8 else -1
        if at >= 0:
            out.append((at, at + len(payload)))
    return out


def _tiny_sequence(root: Path) -> Path:
    return render_demo(root, DemoSpec(frames=10, width=240, height=160, bunches=4))


def _with_extras(src: Path, out: Path) -> None:
    """Copy an MCAP into lz4 chunks of 16 KiB, adding two attachments and two metadata records."""
    with src.open("rb") as fh, out.open("wb") as oh:
        reader = make_reader(fh)
        writer = Writer(oh, chunk_size=16 * 1024, compression=CompressionType.LZ4)
        writer.start(profile="ros2", library="test_mutation")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0)
                )
            writer.add_message(
                channel_ids[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence
            )
        writer.add_attachment(
            1, 2, "calibration.yaml", "application/x-yaml", b"camera_matrix: [1, 0, 0]\n" * 8
        )
        writer.add_attachment(3, 4, "notes.txt", "text/plain", bytes(range(256)))
        writer.add_metadata("robot", {"name": "vine-1", "row": "7"})
        writer.add_metadata("weather", {"sky": "clear"})
        writer.finish()


def _build(name: str, base: Path) -> Source | None:
    """The original recording ``name`` under ``base``, or None where ../shared lacks it."""
    if name.startswith("conv-"):
        seq = _tiny_sequence(base / "seq")
        if name == "conv-zstd":
            out = base / "conv_zstd.mcap"
            sequence_to_recording(seq, out, compression="zstd", chunk_size=16 * 1024)
        elif name == "conv-plain-small-chunks":
            out = base / "conv_plain.mcap"
            sequence_to_recording(seq, out, compression=None, chunk_size=2048)
        else:
            plain = base / "plain.mcap"
            sequence_to_recording(seq, plain)
            out = base / "conv_lz4_extras.mcap"
            _with_extras(plain, out)
        return Source(name, out, out, "mcap")
    shared = {
        "ros2-talker-mcap": ("ros2/talker_mcap", "talker.mcap", "mcap"),
        "ros2-ros-numpy-mcap": ("ros2/ros_numpy_ros2", "ros_numpy_ros2.mcap", "mcap"),
        "ros2-talker-db3": ("ros2/talker_db3", "talker.db3", "db3"),
        "ros1-ros-numpy": ("ros1", "ros_numpy_test.bag", "ros1"),
    }[name]
    folder, file, fmt = shared
    src = RECORDINGS / folder / file
    if not src.is_file():
        return None
    if fmt == "ros1":
        target = base / file
        shutil.copyfile(src, target)
        return Source(name, target, target, fmt)
    root = base / Path(folder).name  # a bag folder: metadata.yaml and the storage file (no -wal/-shm)
    root.mkdir()
    shutil.copyfile(RECORDINGS / folder / "metadata.yaml", root / "metadata.yaml")
    shutil.copyfile(src, root / file)
    return Source(name, root, root / file, fmt)


SOURCE_NAMES = [
    "conv-zstd",
    "conv-plain-small-chunks",
    "conv-lz4-extras",
    "ros2-talker-mcap",
    "ros2-ros-numpy-mcap",
    "ros2-talker-db3",
    "ros1-ros-numpy",
]
_SOURCES: dict[str, Source | None] = {}


@pytest.fixture(scope="module")
def source_base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("mutation_sources")


@pytest.fixture
def source(request: pytest.FixtureRequest, source_base: Path) -> Source:
    name: str = request.param
    if name not in _SOURCES:
        base = source_base / name
        base.mkdir()
        src = _build(name, base)
        if src is not None:
            src.original = read_all(src.root)
            assert src.original.messages, f"{name}: the original recording reads as empty"
            assert not src.original.truncated, f"{name}: the original recording reads as damaged"
            if src.fmt == "mcap":
                src.regions, src.records, src.protected = _mcap_layout(src.target)
            elif src.fmt == "ros1":
                src.regions, src.records = _ros1_layout(src.target)
            else:
                size = src.target.stat().st_size
                src.regions = {"header": [(0, 100)], "anywhere": [(0, size)]}
            src.regions["message"] = _message_regions(src.target, src.original)
        _SOURCES[name] = src
    src = _SOURCES[name]
    if src is None:
        pytest.skip(f"{RECORDINGS} lacks the recording for {name} (../shared is absent)")
    return src


@pytest.fixture(scope="module", autouse=True)
def _report(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    yield
    if not STATS["tried"]:
        return
    line = (
        f"mutation: {STATS['tried']} files tried, {STATS['read']} read "
        f"({STATS['read_all']} with every message, {STATS['read_partial']} with some lost, "
        f"{STATS['read_unchecked']} of them unchecked flips), {STATS['error']} clean errors; "
        f"known bugs hit: {STATS['silent_loss']} silent losses, "
        f"{STATS['attachment_crc']} damaged attachments, "
        f"{STATS['multiline_error']} multi-line errors; "
        f"process: {STATS['process_tried']} tried, {STATS['process_ok']} ok "
        f"({STATS['process_truncated']} truncated), {STATS['process_error']} clean errors"
    )
    print(f"\n{line}")
    for example in SILENT[:12]:
        print(f"  known bug {example}")
    by_kind = {k: v for k, v in sorted(STATS.items()) if ":" in k}
    out = tmp_path_factory.getbasetemp() / "mutation_stats.json"
    report = {"summary": line, "totals": dict(STATS), "by_kind": by_kind, "known_bug_examples": SILENT}
    out.write_text(json.dumps(report, indent=2))


# -- mutations -----------------------------------------------------------------------------------------------
class Mutation:
    def __init__(self, kind: str, data: bytes, what: str) -> None:
        self.kind, self.data, self.what = kind, data, what

    def __repr__(self) -> str:
        return f"Mutation({self.what})"


def mutations(src: Source) -> st.SearchStrategy[Mutation]:
    original = src.target.read_bytes()
    size = len(original)

    @st.composite
    def build(draw: Callable[..., Any]) -> Mutation:
        kind = draw(st.sampled_from(src.kinds))
        if kind == "truncate":
            at = draw(st.integers(0, size - 1))
            return Mutation(kind, original[:at], f"truncated at {at} of {size}")
        if kind == "cut":
            start, end = draw(st.sampled_from(src.records))
            at = draw(st.integers(start + 1, end - 1))
            return Mutation(kind, original[:at] + original[end:], f"record {start}..{end} cut at {at}")
        regions = src.regions[kind]
        buf = bytearray(original)
        flips = []
        for _ in range(draw(st.integers(1, 4))):
            lo, hi = draw(st.sampled_from(regions))
            at = draw(st.integers(lo, hi - 1))
            xor = draw(st.integers(1, 255))
            buf[at] ^= xor
            flips.append(f"{at}^{xor:#04x}")
        return Mutation(kind, bytes(buf), f"{kind} flips {', '.join(flips)}")

    return build()


def checkable(src: Source, kind: str) -> bool:
    """True when the reader can tell this mutation from intact data (yielded messages must be originals)."""
    return kind == "truncate" or (src.fmt == "mcap" and (src.protected or kind == "header"))


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@contextmanager
def mutated_copy(src: Source, mutation: Mutation) -> Iterator[Path]:
    """A copy of the recording (its folder too) with the target file replaced by the mutated bytes."""
    with tempfile.TemporaryDirectory(prefix="mut-") as tmp:
        base = Path(tmp)
        if src.root.is_dir():
            root = base / src.root.name
            shutil.copytree(src.root, root)
            target = root / src.target.name
        else:
            root = target = base / src.root.name
        target.write_bytes(mutation.data)
        yield root


def check_error(err: AgrisortLogsError, path: Path, example: str | None = None) -> None:
    """A clean error: one line naming the recording (``example`` given: a known multi-line bug is counted)."""
    msg = str(err)
    assert msg, f"{type(err).__name__} with an empty message"
    if "\n" in msg and not (example is not None and known_bug("multiline_error", f"{example}: {msg[:80]!r}")):
        pytest.fail(f"{type(err).__name__} message is not one line: {msg!r}")
    assert str(path) in msg, f"{type(err).__name__} message does not name {path}: {msg!r}"


# -- the property --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("source", SOURCE_NAMES, indirect=True)
@settings(
    max_examples=EXAMPLES_PER_SOURCE,
    deadline=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
    ],
)
@given(data=st.data())
def test_mutated_recording_reads_intact_messages_or_fails_cleanly(
    source: Source, data: st.DataObject
) -> None:
    mutation = data.draw(mutations(source), label="mutation")
    note(f"{source.name}: {mutation.what}")
    assert source.original is not None
    STATS["tried"] += 1
    STATS[f"{source.name}:{mutation.kind}"] += 1
    with mutated_copy(source, mutation) as path:
        folder = path if path.is_dir() else path.parent
        before = _snapshot(folder)
        try:
            with time_limit(READ_LIMIT_S):
                got = read_all(path)
        except AgrisortLogsError as err:
            STATS["error"] += 1
            note(f"clean error: {err}")
            check_error(err, path, f"{source.name}: {mutation.what}")
            got = None
        except _Hang:
            pytest.fail(f"{source.name}: reading hung (> {READ_LIMIT_S} s) after {mutation.what}")
        assert _snapshot(folder) == before, "reading changed the input (or wrote beside it)"
    if got is None:
        return
    STATS["read"] += 1
    if not checkable(source, mutation.kind):
        STATS["read_unchecked"] += 1
        return
    extra = [t for t, _ in got.messages - source.original.messages]
    assert not extra, f"{len(extra)} messages that are not in the original, log times {extra[:5]}"
    if got.messages == source.original.messages:
        STATS["read_all"] += 1
    else:
        STATS["read_partial"] += 1
        lost = sum((source.original.messages - got.messages).values())
        total = source.original.messages.total()
        example = f"{source.name}: {mutation.what}: {lost} of {total} lost"
        if not got.truncated and not known_bug("silent_loss", example):
            pytest.fail(f"{lost} of {total} messages lost without a damage note")
    bad = [name for name, _ in got.attachments - source.original.attachments]
    if bad and not known_bug("attachment_crc", f"{source.name}: {mutation.what}: {bad} damaged"):
        pytest.fail(f"attachments that are not in the original: {bad}")


# -- process_recording on mutated copies ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def process_source(source_base: Path) -> Path:
    out = source_base / "process" / "field.mcap"
    out.parent.mkdir(parents=True)
    seq = _tiny_sequence(source_base / "process" / "seq")
    sequence_to_recording(seq, out, compression=None, chunk_size=4096)
    return out


def _process_mutations(path: Path) -> st.SearchStrategy[tuple[str, bytes]]:
    original = path.read_bytes()
    regions, records, _ = _mcap_layout(path)
    size = len(original)

    def flip(at: int, xor: int) -> bytes:
        buf = bytearray(original)
        buf[at] ^= xor
        return bytes(buf)

    chunk = st.sampled_from(regions["chunk"]).flatmap(lambda r: st.integers(r[0], r[1] - 1))
    summary = st.integers(regions["summary"][0][0], size - 1)
    record = st.sampled_from(records).flatmap(
        lambda r: st.tuples(st.just(r), st.integers(r[0] + 1, r[1] - 1))
    )
    return st.one_of(
        st.integers(0, size - 1).map(lambda at: (f"truncated at {at}", original[:at])),
        st.tuples(chunk, st.integers(1, 255)).map(lambda a: (f"chunk flip {a[0]}", flip(*a))),
        st.tuples(summary, st.integers(1, 255)).map(lambda a: (f"summary flip {a[0]}", flip(*a))),
        record.map(lambda r: (f"record {r[0]} cut at {r[1]}", original[: r[1]] + original[r[0][1] :])),
    )


def _files_under(folder: Path) -> list[str]:
    return (
        sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
        if folder.exists()
        else []
    )


@settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_process_mutated_recording_succeeds_or_leaves_nothing(
    process_source: Path, data: st.DataObject
) -> None:
    what, mutated = data.draw(_process_mutations(process_source), label="mutation")
    note(what)
    STATS["process_tried"] += 1
    with tempfile.TemporaryDirectory(prefix="mutproc-") as tmp:
        path = Path(tmp) / "in" / process_source.name
        path.parent.mkdir()
        path.write_bytes(mutated)
        digest = hashlib.sha256(mutated).hexdigest()
        out = Path(tmp) / "out"
        try:
            with time_limit(60):
                summary = process_recording(path, out, ProcessOptions(decode_workers=0))
        except AgrisortLogsError as err:
            STATS["process_error"] += 1
            note(f"clean error: {err}")
            check_error(err, path, what)
            assert _files_under(out) == [], "outputs left behind after an error"
            return
        except _Hang:
            pytest.fail(f"process_recording hung after {what}")
        finally:
            assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, "the input was modified"
            assert _files_under(path.parent) == [path.name], "files written beside the input"
        STATS["process_ok"] += 1
        STATS["process_truncated"] += int(summary.truncated)
        rec_out = out / path.stem
        assert _files_under(rec_out) == sorted(["annotated.mcap", *OUTPUT_FILES])
        assert json.loads((rec_out / "summary.json").read_text())["truncated"] == summary.truncated
        total = sum(1 for _ in _iter_messages(process_source))
        if summary.messages_read != total and not summary.truncated:
            example = f"process: {what}: {total - summary.messages_read} of {total} lost"
            if not known_bug("silent_loss", example):
                pytest.fail(
                    f"{total - summary.messages_read} of {total} messages lost, summary not truncated"
                )
        with open_recording(rec_out / "annotated.mcap") as annotated:
            assert not annotated.truncated
            assert sum(1 for _ in annotated.messages()) == summary.messages_written


def _iter_messages(path: Path) -> Iterator[object]:
    with open_recording(path) as rec:
        yield from rec.messages()


def test_mutation_helpers_are_consistent(tmp_path: Path) -> None:
    """The layouts the mutations rely on match what mcap's own reader sees."""
    seq = _tiny_sequence(tmp_path / "seq")
    path = tmp_path / "r.mcap"
    sequence_to_recording(seq, path, compression="zstd", chunk_size=8 * 1024)
    regions, records, protected = _mcap_layout(path)
    assert protected
    assert len(regions["chunk"]) > 1
    data = path.read_bytes()
    assert data[:8] == MCAP_MAGIC and data[-8:] == MCAP_MAGIC
    assert all(data[s] == 0x06 for s, _ in regions["chunk"])
    assert records[-1][1] == len(data) - 8  # the footer ends where the closing magic starts
    (_op, _len, start, _off, crc) = struct.unpack_from("<BQQQI", data, len(data) - 37)
    assert crc == zlib.crc32(data[start : len(data) - 12])


# -- known library bugs, found by the property test above ----------------------------------------------------
@pytest.fixture(scope="module")
def chunked_recording(source_base: Path) -> Path:
    """An MCAP from the converter: zstd chunks of 16 KiB, schemas and channels inside the first chunk."""
    out = source_base / "known" / "chunked.mcap"
    out.parent.mkdir(parents=True)
    sequence_to_recording(_tiny_sequence(source_base / "known" / "seq"), out, chunk_size=16 * 1024)
    return out


@pytest.mark.parametrize("chunk", [0, 1])
def test_damaged_chunk_opcode_is_reported(chunked_recording: Path, tmp_path: Path, chunk: int) -> None:
    regions, _records, _ = _mcap_layout(chunked_recording)
    at = regions["chunk"][chunk][0]
    data = bytearray(chunked_recording.read_bytes())
    assert data[at] == 0x06
    data[at] ^= 0x01  # the chunk record now reads as a MessageIndex record
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    original = read_all(chunked_recording).messages
    try:
        got = read_all(path)
    except AgrisortLogsError as err:
        check_error(err, path)
        return
    assert got.messages == original or got.truncated, (
        f"{sum((original - got.messages).values())} of {original.total()} messages lost, no damage noted"
    )


def test_damaged_attachment_is_not_yielded_as_intact(source_base: Path, tmp_path: Path) -> None:
    plain = tmp_path / "plain.mcap"
    sequence_to_recording(_tiny_sequence(tmp_path / "seq"), plain, max_frames=2)
    path = tmp_path / "extras.mcap"
    _with_extras(plain, path)
    data = bytearray(path.read_bytes())
    at = bytes(data).find(bytes(range(256)))  # notes.txt's data
    assert at > 0
    data[at + 100] ^= 0xFF
    path.write_bytes(bytes(data))
    try:
        with open_recording(path) as rec:
            notes = [a.data for a in rec.attachments() if a.name == "notes.txt"]
            truncated = rec.truncated
    except AgrisortLogsError as err:
        check_error(err, path)
        return
    assert notes in ([], [bytes(range(256))]), "a damaged attachment was yielded"
    assert notes or truncated, "a damaged attachment was dropped without a damage note"


def test_sqlite_error_message_is_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    sequence_to_recording(_tiny_sequence(tmp_path / "seq"), bag, fmt="ros2-db3", max_frames=2)
    (db,) = bag.glob("*.db3")
    data = bytearray(db.read_bytes())
    at = bytes(data).find(b"topic_id INTEGER NOT NULL")
    assert at > 0
    data[at + len("topic_id INTE")] = ord('"')  # the schema's SQL no longer parses
    db.write_bytes(bytes(data))
    with pytest.raises(AgrisortLogsError) as info:
        read_all(bag)
    check_error(info.value, bag)


def test_db3_with_undecodable_text_fails_cleanly(tmp_path: Path) -> None:
    """Found by the property (UnicodeDecodeError from Db3Recording.__init__), fixed in 331a44a."""
    bag = tmp_path / "bag"
    sequence_to_recording(_tiny_sequence(tmp_path / "seq"), bag, fmt="ros2-db3", max_frames=2)
    (db,) = bag.glob("*.db3")
    data = bytearray(db.read_bytes())
    at = bytes(data).find(b"tabletopicstopics")  # sqlite_master's row for the topics table
    assert at > 0
    data[at + len("table")] ^= 0x80  # "topics" -> "\xf4opics": not UTF-8
    db.write_bytes(bytes(data))
    try:
        read_all(bag)
    except AgrisortLogsError as err:
        check_error(err, bag)
